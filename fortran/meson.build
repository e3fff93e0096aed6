# Fortran sources wrapped by f2py into one extension module, vdwsph._fortran:
# the smoothing kernels, the neighbour search and the pair passes (docs/engine.md),
# the variable-h passes (adaptive.f90),
# with the work arrays the passes keep between calls (workspace.f90).
fortran_sources = files('kernels.f90', 'workspace.f90', 'neighbours.f90', 'pairs.f90',
                        'adaptive.f90')

# The kernel helpers (lucy_norm, kernel_norm, ...) are shared between Fortran
# modules only, so f2py does not wrap them.
fortran_wrapper = custom_target(
  'fortran_wrapper',
  input: fortran_sources,
  output: ['_fortranmodule.c', '_fortran-f2pywrappers2.f90'],
  command: [py, '-m', 'numpy.f2py', '@INPUT@', '-m', '_fortran', '--lower',
            '--build-dir', '@OUTDIR@', 'skip:', 'lucy_norm', 'kernel_norm', 'kernel_slope', 'wendland_w',
            'wendland_f', 'wendland_lap', 'separation', 'grad_factor', 'value_and_dh', 'laplacian',
            'halves', 'kshape', 'fpoly', 'lappoly', ':'],
)

fortran_args = ['-O3', '-funroll-loops']
if get_option('native') and meson.get_compiler('fortran').has_argument('-march=native')
  fortran_args += ['-march=native']
endif

# F2PY_REPORT_ON_ARRAY_COPY makes the wrapper print "copied an array" on
# stderr whenever an argument has to be copied at the boundary; the Python
# wrapper never causes one, and tests/test_fortran_no_copy.py checks that.
py.extension_module(
  '_fortran',
  [fortran_sources, fortran_wrapper, incdir_f2py / 'fortranobject.c'],
  include_directories: [inc_np, inc_f2py],
  dependencies: [py_dep, omp_f],
  c_args: ['-DF2PY_REPORT_ON_ARRAY_COPY=1'],
  fortran_args: fortran_args,
  link_language: 'fortran',
  install: true,
  subdir: 'vdwsph',
)
