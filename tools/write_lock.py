"""Write requirements.txt from a ``pip install --dry-run --report`` resolution.

Usage: python tools/write_lock.py REPORT.json requirements.txt
"""

import json
import sys

HEADER = ('# The one pinned dependency set of moirl_ros: the full resolution of '
          'requirements.in\n'
          '# on Python 3.11 (pip install --dry-run --ignore-installed --report; see '
          "'make lock').\n")


def main() -> int:
    report_path, lock_path = sys.argv[1:3]
    with open(report_path) as f:
        report = json.load(f)
    pins = sorted(f"{item['metadata']['name']}=={item['metadata']['version']}"
                  for item in report['install'])
    with open(lock_path, 'w') as f:
        f.write(HEADER + '\n'.join(pins) + '\n')
    print(f'write_lock: {len(pins)} pins -> {lock_path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
