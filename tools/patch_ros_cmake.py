#!/usr/bin/env python3
"""Point the ROS wheels' exported CMake include dirs at this interpreter.

The ros-* wheels were built in a manylinux container, so their exported
targets (share/*/cmake/*__rosidl_generator_pyExport.cmake) name
/opt/python/cp311-cp311/include/python3.11 and that container's numpy include
dir.  CMake refuses imported targets whose include dirs do not exist, so
building a .srv package fails.  This rewrites both paths, inside the venv
only, to sysconfig.get_path('include') and numpy.get_include().

Run it with the venv's python:  .venv/bin/python tools/patch_ros_cmake.py [VENV]
Idempotent: a second run finds nothing to change.
"""
import pathlib
import re
import sys
import sysconfig

import numpy

# Longer (numpy) pattern first; neither matches the replacement text.
PATTERNS = [
    (re.compile(r'/opt/python/cp3\d+-cp3\d+/lib/python3\.\d+/site-packages/numpy/_core/include'),
     numpy.get_include()),
    (re.compile(r'/opt/python/cp3\d+-cp3\d+/include/python3\.\d+'),
     sysconfig.get_path('include')),
]


def main(argv):
    prefix = pathlib.Path(argv[1] if len(argv) > 1 else sys.prefix).resolve()
    if prefix == pathlib.Path(sys.base_prefix).resolve():
        sys.exit('patch_ros_cmake: refusing to patch outside a venv (%s)' % prefix)
    share = prefix / 'share'
    changed = 0
    for path in sorted(share.glob('*/cmake/*.cmake')):
        text = path.read_text()
        new = text
        for pattern, replacement in PATTERNS:
            new = pattern.sub(lambda _m, r=replacement: r, new)
        if new != text:
            path.write_text(new)
            changed += 1
    print('patch_ros_cmake: %d file(s) patched under %s' % (changed, share))


if __name__ == '__main__':
    main(sys.argv)
