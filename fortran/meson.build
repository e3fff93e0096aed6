# Fortran sources wrapped by f2py into one extension module, vdwsph._fortran.
fortran_sources = files('kernels.f90')

fortran_wrapper = custom_target(
  'fortran_wrapper',
  input: fortran_sources,
  output: ['_fortranmodule.c', '_fortran-f2pywrappers2.f90'],
  command: [py, '-m', 'numpy.f2py', '@INPUT@', '-m', '_fortran', '--lower', '--build-dir', '@OUTDIR@'],
)

py.extension_module(
  '_fortran',
  [fortran_sources, fortran_wrapper, incdir_f2py / 'fortranobject.c'],
  include_directories: [inc_np, inc_f2py],
  dependencies: [py_dep, omp_f],
  fortran_args: ['-O3', '-funroll-loops'],
  link_language: 'fortran',
  install: true,
  subdir: 'vdwsph',
)
