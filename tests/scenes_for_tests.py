"""Small scenes shared by the run tests (fast on every backend)."""

TINY_SCENE = """
[domain]
dimension = 3
box = 6.0
boundary = "periodic"

[fluid]
preset = "water"

[particles]
init = "lattice"
count = 216
mass = 0.4
jitter = 0.1
seed = 7

[numerics]
h = 1.0
H = 2.0
dt = 1e-4
integrator = "{integrator}"
backend = "{backend}"
threads = 1

[[stage]]
name = "hot"
steps = 6
thermostat = "rescale"
temperature = 1.5

[[stage]]
name = "quench"
steps = 6
thermostat = "rescale"
temperature = 0.5

[output]
file = "tiny.h5"
frame_every = 3
log_every = 2
checkpoint_every = 6
"""
