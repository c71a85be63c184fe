"""Check what the setup needs before it creates anything.

Needed: Python 3.11 with headers, a C++ compiler (the compiled capsule-box residual) and
CMake (the interface package).

Usage: python3 tools/check_toolchain.py CXX
"""

import os
import shutil
import sys
import sysconfig


def main() -> int:
    cxx = sys.argv[1] if len(sys.argv) > 1 else 'g++'
    problems = []
    if sys.version_info[:2] != (3, 11):
        problems.append(f'Python 3.11 is required (the ROS Jazzy wheels are cp311), '
                        f'{sys.executable} is {sys.version.split()[0]}; set PYTHON=python3.11')
    include = sysconfig.get_paths()['include']
    if not os.path.exists(os.path.join(include, 'Python.h')):
        problems.append(f'no Python.h in {include}: install the Python development headers')
    if shutil.which(cxx) is None:
        problems.append(f'no C++ compiler: {cxx!r} not found (apt install g++, or set CXX=...)')
    if shutil.which('cmake') is None:
        problems.append('cmake not found (apt install cmake)')
    for problem in problems:
        print(f'check_toolchain: {problem}', file=sys.stderr)
    return 1 if problems else 0


if __name__ == '__main__':
    sys.exit(main())
