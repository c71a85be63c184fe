"""Point the ROS wheels' CMake exports at this machine's Python and numpy headers.

The ros-jazzy-* wheels ship ``*__rosidl_generator_pyExport.cmake`` files that carry the include
directories of the machine that built them (``/opt/python/cp311-cp311/...``). colcon builds of
interface packages then fail to find ``Python.h`` and numpy's headers. Run once after
``pip install``; running it again changes nothing.
"""

import pathlib
import re
import sys
import sysconfig

import numpy


def main() -> int:
    share = pathlib.Path(sys.prefix) / 'share'
    exports = sorted(share.glob('*/cmake/*__rosidl_generator_pyExport.cmake'))
    if not exports:
        print(f'fix_ros_wheels: no *__rosidl_generator_pyExport.cmake under {share}; '
              'are the ROS wheels installed?', file=sys.stderr)
        return 1
    python_include = sysconfig.get_paths()['include']
    numpy_include = numpy.get_include()
    changed = 0
    for path in exports:
        text = path.read_text()
        fixed = re.sub(r'/opt/python/cp\d+-cp\d+/include/python[\d.]+', python_include, text)
        fixed = re.sub(r'/opt/python/cp\d+-cp\d+/lib/python[\d.]+/site-packages/numpy/'
                       r'_core/include', numpy_include, fixed)
        if fixed != text:
            path.write_text(fixed)
            changed += 1
    leftover = [p for p in exports if '/opt/python/' in p.read_text()]
    if leftover:
        print(f'fix_ros_wheels: build-machine paths remain in {leftover[0]}', file=sys.stderr)
        return 1
    print(f'fix_ros_wheels: {changed} of {len(exports)} CMake exports rewritten '
          f'(python {python_include}, numpy {numpy_include})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
