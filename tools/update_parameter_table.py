"""Rewrite README.md's generated tables: the name kept for ``tools/update_readme.py``, which does it all."""

import pathlib
import runpy

runpy.run_path(str(pathlib.Path(__file__).with_name('update_readme.py')), run_name='__main__')
