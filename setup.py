"""Build of the moirl_ros ament_python package (colcon) and of its console scripts (pip)."""

import glob
import os

from setuptools import find_packages, setup

PACKAGE = 'moirl_ros'
HERE = os.path.dirname(os.path.realpath(__file__))

NODES = {
    'sim_node': 'sim_bridge.sim_node:main',
    'demo_recorder': 'moirl_ros.nodes.demo_recorder:main',
    'irl_node': 'moirl_ros.nodes.irl_node:main',
    'mpc_node': 'moirl_ros.nodes.mpc_node:main',
    'hand_guide': 'moirl_ros.nodes.hand_guide:main',
    'teach_ui': 'moirl_ros.nodes.teach_ui:main',
}


def _cmeel_prefix():
    """Return the cmeel prefix of the pip-installed Pinocchio/Crocoddyl stack, or None.

    Searched on sys.path: under colcon sys.prefix is install/<pkg>, not the venv.
    """
    import sys
    for entry in sys.path:
        key = 'cmeel.prefix'
        if key in entry:
            prefix = entry[:entry.index(key) + len(key)]
            if os.path.isdir(os.path.join(prefix, 'include', 'crocoddyl')):
                return prefix
    return None


def native_extensions():
    """Compiled parts of the core (moirl_ros/native/): the capsule-box Crocoddyl residual.

    Built against the headers and libraries of the cmeel wheels (pin, crocoddyl, cmeel-eigen,
    cmeel-boost). Set MOIRL_ROS_NO_NATIVE=1 to skip it; the package then falls back to the
    pure-Python residual (slower, same maths).
    """
    import sys
    from setuptools import Extension
    if os.environ.get('MOIRL_ROS_NO_NATIVE', '') not in ('', '0'):
        return []
    prefix = _cmeel_prefix()
    if prefix is None:
        raise SystemExit(
            'moirl_ros: cannot build moirl_ros.native._native: no cmeel prefix with crocoddyl '
            'headers on sys.path (pip install pin==4.0.0 crocoddyl==3.2.1 cmeel-eigen), '
            'or set MOIRL_ROS_NO_NATIVE=1 to use the pure-Python fallback')
    include = os.path.join(prefix, 'include')
    lib = os.path.join(prefix, 'lib')
    src = os.path.join(HERE, 'moirl_ros', 'native')  # absolute: colcon runs in build/<pkg>
    return [Extension(
        'moirl_ros.native._native',
        sources=[os.path.join(src, 'capsule_box.cpp'), os.path.join(src, 'module.cpp')],
        depends=[os.path.join(src, 'capsule_box.hpp')],
        include_dirs=[src, include, os.path.join(include, 'eigen3'),
                      os.path.join(include, 'pinocchio', 'deprecated')],
        define_macros=[('PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION', None),
                       ('BOOST_MPL_LIMIT_LIST_SIZE', '30'),
                       ('BOOST_MPL_LIMIT_VECTOR_SIZE', '30'),
                       ('BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS', None),
                       ('NDEBUG', None)],
        library_dirs=[lib],
        runtime_library_dirs=[lib],
        libraries=['crocoddyl', 'pinocchio_default',
                   'boost_python%d%d' % sys.version_info[:2]],
        extra_compile_args=['-std=c++17', '-O2', '-g0', '-Wno-deprecated-declarations'],
        language='c++',
    )]


def native_cmdclass():
    """build_ext that fails loudly, naming the problem, when there is no C++ compiler."""
    import shutil
    from setuptools.command.build_ext import build_ext

    class BuildExt(build_ext):

        def finalize_options(self):
            super().finalize_options()
            # Two translation units of heavy templates: compile them side by side unless
            # told otherwise (-j N); about 0.9-1.3 GB of memory each.
            if self.parallel is None:
                self.parallel = min(2, os.cpu_count() or 1)

        def build_extensions(self):
            # distutils compiles .cpp with compiler_so (CC) and links with compiler_cxx (CXX).
            for attr in ('compiler_so', 'compiler_cxx'):
                cmd = getattr(self.compiler, attr, None) or ['c++']
                if self.extensions and shutil.which(cmd[0]) is None:
                    raise SystemExit(
                        f'moirl_ros: no C++ compiler found ({cmd[0]!r} is not on PATH): '
                        'install g++ (apt-get install g++) to build the compiled capsule-box '
                        'residual, or set MOIRL_ROS_NO_NATIVE=1 to use the pure-Python fallback')
            # The C-only flag makes g++ warn on every file.
            for flag in ('-Wstrict-prototypes',):
                if flag in self.compiler.compiler_so:
                    self.compiler.compiler_so.remove(flag)
            super().build_extensions()

    return {'build_ext': BuildExt}


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=['moirl_ros', 'moirl_ros.*', 'sim_bridge', 'sim_bridge.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config',
         sorted(os.path.relpath(f, HERE)
                for f in glob.glob(os.path.join(HERE, 'config', '*.yaml')))),
        # ros2 launch moirl_ros <file> (docs/install_ros.md#launch-files)
        ('share/' + PACKAGE + '/launch',
         sorted(os.path.relpath(f, HERE)
                for f in glob.glob(os.path.join(HERE, 'launch', '*.launch.py')))),
    ],
    package_data={'moirl_ros': ['dds/*.xml']},
    ext_modules=native_extensions(),
    cmdclass=native_cmdclass(),
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='moirl_ros developers',
    description='Online cost learning with MO-IRL on ROS 2',
    license='BSD-3-Clause',
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in NODES.items()]
        + ['moirl = moirl_ros.cli:main'],
    },
)
