"""Write test/module_seconds.json from a pytest junit XML: wall seconds per test module.

Usage: ``python scripts/module_seconds.py run.xml > test/module_seconds.json`` (a run with
``--junitxml=run.xml``).  test/conftest.py hands the longest modules out first to the
pytest-xdist workers; the numbers only order the work, so a stale file costs time, never a
result.  Modules under 3 s are left out (they go last, in their random order).
"""

import collections
import json
import sys
import xml.etree.ElementTree as ET


def module_seconds(path):
    """Return {module path: summed test time in s} of the junit XML at ``path``."""
    seconds = collections.Counter()
    for case in ET.parse(path).getroot().iter('testcase'):
        module = case.get('classname', '').replace('.', '/') + '.py'
        seconds[module] += float(case.get('time', 0.0))
    return seconds


if __name__ == '__main__':
    totals = module_seconds(sys.argv[1])
    json.dump({m: round(s, 1) for m, s in totals.most_common() if s >= 3.0}, sys.stdout, indent=1)
    sys.stdout.write('\n')
