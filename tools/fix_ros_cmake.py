"""Point the ROS message wheels' exported CMake files at this venv's Python and numpy headers.

The ros-jazzy-* wheels are built in a manylinux container whose interpreter lives under
/opt/python/...; their `*__rosidl_generator_pyExport.cmake` files keep those include paths, so
building a custom interface package against them fails. Idempotent: files already pointing at
this venv are left alone. Usage: python tools/fix_ros_cmake.py VENV
"""

from __future__ import annotations

import re
import sys
import sysconfig
from pathlib import Path

import numpy

BUILDER_PY_INCLUDE = re.compile(r"/opt/python/cp\d+-cp\d+/include/python\d+\.\d+")
BUILDER_NUMPY_INCLUDE = re.compile(
    r"/opt/python/cp\d+-cp\d+/lib/python\d+\.\d+/site-packages/numpy/(?:_)?core/include"
)


def main(venv: str) -> int:
    py_include = sysconfig.get_paths()["include"]
    np_include = numpy.get_include()
    fixed = 0
    for path in Path(venv, "share").glob("**/*.cmake"):
        text = path.read_text()
        if "/opt/python/" not in text:
            continue
        # numpy first: its path contains the interpreter prefix matched by the other pattern.
        new = BUILDER_NUMPY_INCLUDE.sub(np_include, text)
        new = BUILDER_PY_INCLUDE.sub(py_include, new)
        if new != text:
            path.write_text(new)
            fixed += 1
    if fixed:
        print(f"[setup] rewrote Python/numpy include paths in {fixed} ROS CMake export files")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
