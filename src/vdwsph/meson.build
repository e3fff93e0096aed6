# Cython extension modules: per-particle EOS updates and the Cython pair loops.
cython_args = ['-X', 'boundscheck=False', '-X', 'wraparound=False', '-X', 'cdivision=True',
               '-X', 'initializedcheck=False', '-X', 'language_level=3']
c_args = ['-O3', '-fno-math-errno', '-DNPY_NO_DEPRECATED_API=NPY_1_9_API_VERSION']
if get_option('native') and meson.get_compiler('c').has_argument('-march=native')
  c_args += ['-march=native', '-ffp-contract=fast']
endif

build_info = configuration_data()
# vdwsph._build records the flags (the benchmarks report them).
native_build = c_args.contains('-march=native') and fortran_args.contains('-march=native')
build_info.set('NATIVE', native_build ? 'True' : 'False')
build_info.set('FORTRAN_ARGS', ' '.join(fortran_args))
build_info.set('C_ARGS', ' '.join(c_args))
py.install_sources(
  configure_file(input: '_build.py.in', output: '_build.py', configuration: build_info),
  subdir: 'vdwsph',
)

foreach name : ['_adaptive', '_advance', '_collide', '_eos', '_neighbours', '_pairs']
  py.extension_module(
    name,
    name + '.pyx',
    cython_args: cython_args,
    c_args: c_args,
    include_directories: [inc_np],
    dependencies: [py_dep, omp_c],
    install: true,
    subdir: 'vdwsph',
  )
endforeach
