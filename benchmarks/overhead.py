"""Python overhead: the fixed cost of a backend call, an evaluation and a step.

With 8 particles in a box of side 10 the compiled loops have almost nothing
to do, so the time of a call is what the Python layer costs (argument
checks, array wrapping, allocation of outputs, the EOS, tensors, the
integrator's bookkeeping).  For the paper's 1000-particle scene the same
evaluation is split into the time inside the backend's passes and the rest.
"""

from __future__ import annotations

from benchmarks.record import Context, Result
from benchmarks.systems import lattice_state, make_model, paper_fluid, set_temperature
from benchmarks.timing import TimedBackend, measure
from vdwsph import backends
from vdwsph.integrate import make_integrator

NAME = "overhead"
TITLE = "Python overhead per call, evaluation and step"
DT = 1e-4


def _tiny_costs(be_name: str, repeats: int) -> dict[str, float]:
    tb = TimedBackend(backends.create(be_name, threads=1), keep_args=True)
    model = make_model(paper_fluid(), tb, method="all_pairs", threads=1)
    state = set_temperature(lattice_state(2, 0.4 / 125.0), model, 1.5)  # 8 particles, box 10
    model.evaluate(state)
    out = {p: measure(tb.replay(p), repeats).best for p in ("densities", "gradients", "rates")}
    out["Model.evaluate"] = measure(lambda: model.evaluate(state), repeats).best
    integrator = make_integrator("heun", model, hard_collision=0.6)
    out["Heun step"] = measure(lambda: integrator.step(state, DT), repeats).best
    return out


def _split(be_name: str, threads: int, repeats: int) -> dict[str, float]:
    tb = TimedBackend(backends.create(be_name, threads=threads))
    model = make_model(paper_fluid(), tb, method="all_pairs", threads=threads)
    state = set_temperature(lattice_state(10, 0.4), model, 1.5)
    model.evaluate(state)
    tb.reset()
    t = measure(lambda: model.evaluate(state), repeats, warmup=False)
    calls = t.repeats * t.loops
    return {"evaluation": t.best, "passes": tb.total / calls,
            "outside": t.total / calls - tb.total / calls}


def run(ctx: Context) -> Result:
    names = [b for b in ("fortran", "cython", "numpy") if b in backends.available()]
    res = Result(NAME, TITLE, parameters={"tiny_n": 8, "paper_n": 1000, "backends": names})
    tiny = res.table("Fixed cost with 8 particles (us per call, 1 thread)",
                     ["backend", "densities", "gradients", "rates", "Model.evaluate",
                      "Heun step"])
    for name in names:
        c = _tiny_costs(name, ctx.repeats)
        tiny.add(name, *[1e6 * c[k] for k in ("densities", "gradients", "rates",
                                               "Model.evaluate", "Heun step")])
        res.headline[f"{name}: Model.evaluate fixed cost, us"] = 1e6 * c["Model.evaluate"]
    split = res.table("One evaluation of the paper's scene (1000 particles, all-pairs list)",
                      ["backend", "threads", "evaluation ms (min)", "in backend passes ms",
                       "outside the passes ms", "outside, fraction"])
    for name in [n for n in names if n != "numpy"]:
        for threads in (1, 2):
            s = _split(name, threads, ctx.repeats)
            mean = s["passes"] + s["outside"]
            split.add(name, threads, 1e3 * s["evaluation"], 1e3 * s["passes"],
                      1e3 * s["outside"], s["outside"] / mean)
            res.headline[f"{name}, {threads} thread(s): fraction of an evaluation outside "
                         "the passes"] = s["outside"] / mean
    res.notes.append("'Outside the passes' is the mean evaluation time minus the mean time "
                     "inside the backend calls: the EOS, pressure tensors, neighbour-list "
                     "displacement check and Python.")
    return res
