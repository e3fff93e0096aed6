# Fortran sources wrapped by f2py into one extension module, vdwsph._fortran:
# the smoothing kernels, the neighbour search and the pair passes (docs/engine.md),
# the variable-h passes (adaptive.f90).
fortran_sources = files('kernels.f90', 'neighbours.f90', 'pairs.f90', 'adaptive.f90')

# pair_physics.f90, the interaction of one pair, rows.f90, the row split of
# the threaded passes, and geometry.f90, the minimum image, are not sources of
# their own: neighbours.f90, pairs.f90 and adaptive.f90 include them, so that
# their loops inline them.  Meson does not track Fortran includes, so the three
# are compiled from copies in the build directory that are made again whenever
# an included file changes (the include is found through the source directory
# on the include path).
includes = files('pair_physics.f90', 'rows.f90', 'geometry.f90')
pair_loops = custom_target(
  'pair_loops',
  input: ['neighbours.f90', 'pairs.f90', 'adaptive.f90'],
  output: ['neighbours.f90', 'pairs.f90', 'adaptive.f90'],
  depend_files: includes,
  command: [py, '-c', 'import shutil, sys; n = len(sys.argv) // 2; '
            + '[shutil.copyfile(a, b) for a, b in zip(sys.argv[1:n + 1], sys.argv[n + 1:])]',
            '@INPUT@', '@OUTPUT@'],
)

# The kernel helpers of module kernels (lucy_norm, kernel_norm, ...) are shared
# between Fortran modules only, so f2py does not wrap them; modules pairs and
# adaptive (with what they include) keep their helpers private.
fortran_wrapper = custom_target(
  'fortran_wrapper',
  input: fortran_sources,
  output: ['_fortranmodule.c', '_fortran-f2pywrappers2.f90'],
  depend_files: includes,
  command: [py, '-m', 'numpy.f2py', '@INPUT@', '-m', '_fortran', '--lower',
            '--build-dir', '@OUTDIR@', 'skip:', 'lucy_norm', 'kernel_norm', 'kernel_slope',
            'wendland_w', 'wendland_f', 'wendland_lap', ':'],
)

# The included pair physics (pair_physics.f90) holds the terms of both the
# fixed-h and the variable-h loops; each module leaves the others' unused.
fortran_args = ['-O3', '-funroll-loops', '-Wno-unused-function']
if get_option('native') and meson.get_compiler('fortran').has_argument('-march=native')
  fortran_args += ['-march=native']
endif

# F2PY_REPORT_ON_ARRAY_COPY makes the wrapper print "copied an array" on
# stderr whenever an argument has to be copied at the boundary; the Python
# wrapper never causes one, and tests/test_fortran_no_copy.py checks that.
py.extension_module(
  '_fortran',
  [files('kernels.f90'), pair_loops, fortran_wrapper,
   incdir_f2py / 'fortranobject.c'],
  include_directories: [inc_np, inc_f2py],
  dependencies: [py_dep, omp_f],
  c_args: ['-DF2PY_REPORT_ON_ARRAY_COPY=1'],
  fortran_args: fortran_args,
  link_language: 'fortran',
  install: true,
  subdir: 'vdwsph',
)
