"""Rewrite the generated tables of README.md and docs/: ``python tools/update_readme.py [--check]``.

* README.md, between ``<!-- parameters: begin ... -->`` and ``<!-- parameters: end -->``: the parameter
  table, from the option spec (``python -m formclosure_ros.ros.parameters`` prints it);
* README.md, between ``<!-- layout: begin ... -->`` and ``<!-- layout: end -->``: one row per package of
  ``formclosure_ros/``, its ``__init__.py`` docstring's first paragraph;
* docs/layout.md, between the same layout markers: one row per module (``*.py``, and the C sources), the
  first paragraph of its docstring (of its leading comment for C).

The layout is read with :mod:`ast`, not imported, so it needs neither ROS nor the built extension.
``--check`` writes nothing and exits 1 when a file is stale (``test/test_readme.py`` checks the same).
"""

from __future__ import annotations

import ast
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'formclosure_ros'
README = ROOT / 'README.md'
LAYOUT = ROOT / 'docs' / 'layout.md'

#: The packages in their layer order (each imports only those before it; test/test_layers.py checks it).
PACKAGES = ('common', 'geometry', 'solver', 'scene', 'hand', 'planning', 'catalogue', 'cli', 'ros',
            'benchmarks')
LAYOUT_BEGIN = '<!-- layout: begin'
LAYOUT_END = '<!-- layout: end -->'
PARAMETERS_BEGIN = '<!-- parameters: begin'
PARAMETERS_END = '<!-- parameters: end -->'
#: Packages free of ROS (the layer test checks that they import none).
ROS_FREE = ('common', 'geometry', 'solver', 'scene', 'hand', 'planning', 'catalogue', 'cli')


def _markdown(text: str) -> str:
    """A docstring's rST as one Markdown table cell: ``code`` -> `code`, :role:`~a.b` -> `b`, | escaped."""
    def role(match: re.Match) -> str:
        target = match.group(2)
        return '`' + (target.rsplit('.', 1)[-1] if match.group(1) else target) + '`'

    text = re.sub(r':[a-z]+:`(~?)([^`]+)`', role, text)
    text = text.replace('``', '`')
    return ' '.join(text.split()).replace('|', '\\|')


def summary(path: pathlib.Path) -> str:
    """The first paragraph of a module's docstring (of a C file's leading ``/* ... */`` comment)."""
    source = path.read_text()
    if path.suffix == '.c':
        match = re.match(r'\s*/\*(.*?)\*/', source, re.S)
        lines = match.group(1).splitlines() if match else []
        doc = '\n'.join(line.strip().lstrip('*').strip() for line in lines)
    else:
        doc = ast.get_docstring(ast.parse(source, filename=str(path))) or ''
    first = doc.strip().split('\n\n')[0].strip()
    if not first:
        shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
        raise SystemExit(f'{shown}: no docstring; its first line says what the module holds')
    return _markdown(first)


def modules(package: str) -> list[pathlib.Path]:
    """A package's modules (``__init__.py`` first, then by name) and its C sources."""
    folder = PACKAGE / package
    files = [p for p in folder.rglob('*') if p.suffix in ('.py', '.c') and '__pycache__' not in p.parts]
    return sorted(files, key=lambda p: (p.name != '__init__.py', str(p.relative_to(folder))))


def packages() -> list[str]:
    found = sorted(p.name for p in PACKAGE.iterdir() if (p / '__init__.py').is_file())
    unknown = set(found) - set(PACKAGES)
    if unknown:
        raise SystemExit(f'packages {sorted(unknown)} are not in PACKAGES of tools/update_readme.py: '
                         'add them in their layer order')
    return [p for p in PACKAGES if p in found]


def package_table() -> str:
    """README's table: one row per package."""
    rows = ['| package | what it holds | ROS |', '| --- | --- | --- |']
    for package in packages():
        what = summary(PACKAGE / package / '__init__.py')
        ros = 'no' if package in ROS_FREE else 'yes'
        rows.append(f'| [`{package}/`](docs/layout.md#{package}) | {what} | {ros} |')
    return '\n'.join(rows) + '\n'


def module_table() -> str:
    """docs/layout.md's tables: per package, one row per module."""
    parts = []
    for package in packages():
        rows = [f'### {package}', '', summary(PACKAGE / package / '__init__.py'), '',
                '| module | what it holds |', '| --- | --- |']
        for path in modules(package):
            if path.name == '__init__.py':
                continue
            rows.append(f'| `{path.relative_to(PACKAGE).as_posix()}` | {summary(path)} |')
        parts.append('\n'.join(rows) + '\n')
    return '\n'.join(parts)


def parameter_table() -> str:
    sys.path.insert(0, str(ROOT))  # this tree's package, not an installed copy
    from formclosure_ros.ros.parameters import readme_table
    return readme_table()


def between(text: str, begin: str, end: str, name: str) -> tuple[int, int]:
    """Where the generated part lies: after the line of ``begin``, up to ``end``."""
    if begin not in text or end not in text:
        raise SystemExit(f'{name}: markers {begin!r} ... {end!r} not found')
    start = text.index('\n', text.index(begin)) + 1
    return start, text.index(end, start)


def generated(path: pathlib.Path, text: str) -> str:
    """``text`` (the content of ``path``) with its generated parts rewritten."""
    tables = [(LAYOUT_BEGIN, LAYOUT_END, module_table if path == LAYOUT else package_table)]
    if path == README:
        tables.append((PARAMETERS_BEGIN, PARAMETERS_END, parameter_table))
    for begin, end, make in tables:
        start, stop = between(text, begin, end, path.name)
        text = text[:start] + make() + text[stop:]
    return text


def main(argv: list[str]) -> int:
    check = '--check' in argv
    stale = []
    for path in (README, LAYOUT):
        text = path.read_text()
        new = generated(path, text)
        if new != text:
            stale.append(path.relative_to(ROOT).as_posix())
            if not check:
                path.write_text(new)
    if check and stale:
        print(f'stale: {", ".join(stale)}; run `python tools/update_readme.py`', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
