# Cython extension modules: per-particle EOS updates and the Cython pair loops.
cython_args = ['-X', 'boundscheck=False', '-X', 'wraparound=False', '-X', 'cdivision=True',
               '-X', 'initializedcheck=False', '-X', 'language_level=3']
c_args = ['-O3', '-fno-math-errno', '-DNPY_NO_DEPRECATED_API=NPY_1_9_API_VERSION']
if get_option('native')
  c_args += ['-march=native', '-ffp-contract=fast']
endif

foreach name : ['_advance', '_collide', '_eos', '_neighbours', '_pairs']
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
