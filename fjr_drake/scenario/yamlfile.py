"""Reading the YAML input files (scenarios, uncertainty models) with one-line errors.

Drake's `yaml_load_typed` names an unknown key, but on its own a syntax error
surfaces as PyYAML's multi-line message, an empty file as "YAML root was a
NoneType" (or, given as text, a TypeError), and a path that is a directory as
"not found". `read_yaml` checks the path and parses the text once with
PyYAML, composing nodes only (a tag such as `!Uniform` needs no constructor
there), and returns the text and the root node, so that a loader can also
name the line of a node. Every problem is one line that starts with the
file's name: `FILE:LINE:COLUMN: problem`.
"""

from __future__ import annotations

import dataclasses
import difflib
import typing
from pathlib import Path

import yaml

from fjr_drake.errors import InputFileError, one_line

__all__ = ["MAX_INPUT_BYTES", "check_size", "node_line", "parse_yaml", "read_yaml", "unknown_key"]

#: The largest input file read (bytes). The largest file the package ships is a few kB;
#: a scenario or uncertainty model of 1 MiB would be thousands of lines. Parsing grows
#: with the file (a 50 MB scenario had no answer after 400 s, at 4 GB), so a larger one
#: is refused before it is read.
MAX_INPUT_BYTES = 1 << 20


def check_size(path: Path, what: str, limit: int = MAX_INPUT_BYTES) -> None:
    """Raise InputFileError (one line) if the file at `path` is larger than `limit`."""
    size = path.stat().st_size
    if size > limit:
        raise InputFileError(
            f"{path}: the {what} is {size:,} bytes, more than the {limit:,} an input file may "
            "have; is it the right file?"
        )


def read_yaml(path: str | Path, what: str) -> tuple[str, yaml.MappingNode]:
    """The text of the YAML file at `path` and its root mapping node.

    `what` names the file in messages ("scenario file"). Raises
    FileNotFoundError, IsADirectoryError or InputFileError (a ValueError)
    with one line each.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{what} {path} is a directory, not a YAML file")
    if not path.exists():
        raise FileNotFoundError(f"{what} not found: {path}")
    check_size(path, what)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(
            f"{path}: not a YAML text file (byte {exc.start} is not UTF-8)"
        ) from None
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read it ({exc.strerror})") from None
    return text, parse_yaml(text, str(path))


def parse_yaml(text: str, name: str) -> yaml.MappingNode:
    """The root node of `text`, which must be one YAML mapping; `name` starts each message."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        raise InputFileError(_syntax_message(name, exc)) from None
    except yaml.YAMLError as exc:
        raise InputFileError(f"{name}: YAML error: {one_line(exc)}") from None
    if root is None:
        raise InputFileError(f"{name}: the file is empty (expected YAML `key: value` lines)")
    if not isinstance(root, yaml.MappingNode):
        kind = "list" if isinstance(root, yaml.SequenceNode) else "single value"
        raise InputFileError(
            f"{node_line(name, root)}: expected YAML `key: value` lines, got a {kind}"
        )
    return root


def _schema_fields(schema) -> dict[str, object] | None:
    """{key: type} of a dataclass or of a Drake struct (`SimulatorConfig.__fields__`);
    None for anything else (a number, a list, a variant)."""
    if isinstance(schema, type) and dataclasses.is_dataclass(schema):
        hints = typing.get_type_hints(schema)
        return {f.name: hints.get(f.name) for f in dataclasses.fields(schema)}
    fields = getattr(schema, "__fields__", None)
    if isinstance(schema, type) and isinstance(fields, tuple):
        return {f.name: f.type for f in fields}
    return None


def unknown_key(root: yaml.MappingNode, schema, name: str, prefix: str = "") -> str | None:
    """The first key under `root` that `schema` (a dataclass, or a Drake struct) does
    not have, looked for in nested mappings too, as one line: `FILE:LINE: unknown key
    'a.b'; did you mean 'c'?` (or the keys there, when none is close); None when every
    key is known. `prefix` is the dotted path of `root`."""
    fields = _schema_fields(schema)
    if fields is None or not isinstance(root, yaml.MappingNode):
        return None
    for key_node, value in root.value:
        key = key_node.value
        path = f"{prefix}{key}"
        if key not in fields:
            close = difflib.get_close_matches(key, list(fields), n=1)
            hint = (
                f"did you mean {close[0]!r}?" if close else f"the keys there: {', '.join(fields)}"
            )
            return f"{node_line(name, key_node)}: unknown key {path!r}; {hint}"
        found = unknown_key(value, fields[key], name, f"{path}.")
        if found:
            return found
    return None


def node_line(name: str, node: yaml.Node) -> str:
    """`FILE:LINE` of a node (1-based)."""
    return f"{name}:{node.start_mark.line + 1}"


def _syntax_message(name: str, exc: yaml.MarkedYAMLError) -> str:
    mark = exc.problem_mark or exc.context_mark
    where = f"{name}:{mark.line + 1}:{mark.column + 1}" if mark is not None else name
    problem = one_line(exc.problem or "invalid YAML")
    context = ""
    if exc.context and exc.context_mark is not None and exc.context_mark is not mark:
        context = f" ({one_line(exc.context)} from line {exc.context_mark.line + 1})"
    return f"{where}: YAML syntax error: {problem}{context}"
