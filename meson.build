project(
  'vdwsph',
  'c', 'fortran', 'cython',
  version: '0.1.0',
  license: 'BSD-3-Clause',
  meson_version: '>=1.2.0',
  default_options: ['buildtype=release', 'b_ndebug=if-release', 'c_std=c11'],
)

py = import('python').find_installation(pure: false)
py_dep = py.dependency()

incdir_numpy = run_command(
  py, ['-c', 'import numpy; print(numpy.get_include())'], check: true,
).stdout().strip()
incdir_f2py = run_command(
  py, ['-c', 'import numpy.f2py; print(numpy.f2py.get_include())'], check: true,
).stdout().strip()
inc_np = include_directories(incdir_numpy)
inc_f2py = include_directories(incdir_f2py)

# OpenMP where the compilers have it; the code is correct without it.
omp_c = dependency('openmp', language: 'c', required: false)
omp_f = dependency('openmp', language: 'fortran', required: false)

subdir('fortran')
subdir('src/vdwsph')

# Pure-Python sources: installed as a tree so new modules need no build edits.
install_subdir(
  'src/vdwsph',
  install_dir: py.get_install_dir(),
  exclude_files: ['meson.build', '_build.py.in', '_adaptive.pyx', '_advance.pyx', '_collide.pyx', '_eos.pyx', '_neighbours.pyx',
                  '_pairs.pyx', '_geometry.pxd', '_blocks.pxd', '_pair_physics.pxd'],
)
