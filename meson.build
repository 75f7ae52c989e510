project('dasph', 'c', 'fortran',
  version : '0.1.0',
  license : 'MIT',
  meson_version : '>= 1.1.0',
  default_options : ['buildtype=release', 'warning_level=1', 'b_ndebug=if-release'],
)

py = import('python').find_installation(pure : false)
py_dep = py.dependency()
omp = dependency('openmp')

# numpy and f2py headers, as paths relative to the build directory (meson
# rejects absolute include paths that point into the source tree's parents).
incdir_numpy = run_command(py,
  ['-c', 'import os, numpy; print(os.path.relpath(numpy.get_include()))'],
  check : true).stdout().strip()
incdir_f2py = run_command(py,
  ['-c', 'import os, numpy.f2py; print(os.path.relpath(numpy.f2py.get_include()))'],
  check : true).stdout().strip()
inc_np = include_directories(incdir_numpy, incdir_f2py)

# Only the thin API is scanned by f2py; the physics modules are compiled as is.
core_wrappers = custom_target('_core_wrappers',
  input : 'fortran/api.f90',
  output : ['_coremodule.c', '_core-f2pywrappers.f'],
  command : [py, '-m', 'numpy.f2py', '@INPUT@', '-m', '_core', '--lower',
             '--build-dir', '@OUTDIR@'],
)

physics_sources = files(
  'fortran/kinds.f90',
  'fortran/parallel.f90',
  'fortran/kernels.f90',
  'fortran/binning.f90',
  'fortran/kernel_sums.f90',
  'fortran/adaptive_smoothing.f90',
  'fortran/bed_profile.f90',
  'fortran/momentum.f90',
  'fortran/voellmy.f90',
  'fortran/earth_pressure.f90',
  'fortran/pore_pressure.f90',
  'fortran/timestep.f90',
  'fortran/periodic.f90',
  'fortran/basin_edge.f90',
  'fortran/barrier_impact.f90',
  'fortran/grid_sums.f90',
)

# -fno-split-loops: the pair sweep pads each row of candidates to whole vectors with lanes
# masked by a test on the index; split at that test, the loop fell back to a scalar one
# for rows shorter than a vector pair (kernel_sums::pair_sums)
# -fno-semantic-interposition: the core is a Python extension, whose symbols nothing
# interposes; without it -fPIC keeps every public module procedure (earth_pressure's bounds,
# say) out of line in its own module's loops, which then stay scalar
fortran_args = ['-O3', '-funroll-loops', '-fno-math-errno', '-fno-split-loops', '-fno-semantic-interposition']
if get_option('native')
  # The core is built on the machine that runs it (make setup), so its vector units can be used.
  fortran_args += ['-march=native']
endif
if get_option('runtime_checks')
  fortran_args = ['-O0', '-g', '-fcheck=all', '-ffpe-trap=invalid,zero,overflow',
                  '-finit-real=snan']
endif

py.extension_module('_core',
  physics_sources + ['fortran/api.f90', core_wrappers,
                     incdir_f2py / 'fortranobject.c'],
  include_directories : inc_np,
  dependencies : [py_dep, omp],
  fortran_args : fortran_args,
  # Report any array that f2py would copy at the boundary (there must be none).
  c_args : ['-DF2PY_REPORT_ON_ARRAY_COPY=1'],
  install : true,
  subdir : 'dasph',
)

py.install_sources(
  [
    'pydriver/dasph/__init__.py',
    'pydriver/dasph/__main__.py',
    'pydriver/dasph/analytic.py',
    'pydriver/dasph/calibrate.py',
    'pydriver/dasph/cli.py',
    'pydriver/dasph/config.py',
    'pydriver/dasph/design.py',
    'pydriver/dasph/diagnostics.py',
    'pydriver/dasph/engine.py',
    'pydriver/dasph/export.py',
    'pydriver/dasph/geometry.py',
    'pydriver/dasph/monitor.py',
    'pydriver/dasph/output.py',
    'pydriver/dasph/peak_fields.py',
    'pydriver/dasph/plots.py',
    'pydriver/dasph/progress.py',
    'pydriver/dasph/runner.py',
    'pydriver/dasph/scene.py',
    'pydriver/dasph/solver.py',
    'pydriver/dasph/study.py',
    'pydriver/dasph/sweep.py',
    'pydriver/dasph/sweep_figures.py',
    'pydriver/dasph/terms.py',
    'pydriver/dasph/topography.py',
  ],
  subdir : 'dasph',
)
