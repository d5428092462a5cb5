"""Rewrite README.md's parameter table (between its ``<!-- parameters: ... -->`` markers) from the spec."""

import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this tree's package, not an installed copy

from formclosure_ros.ros.parameters import readme_table  # noqa: E402

README = ROOT / 'README.md'

text = README.read_text()
begin = text.index('\n', text.index('<!-- parameters: begin')) + 1
end = text.index('<!-- parameters: end -->')
README.write_text(text[:begin] + readme_table() + text[end:])
