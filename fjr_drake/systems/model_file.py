"""Reading a robot's model file with Drake's parser: what the two-link loader
(`systems.arm_file`), the n-joint loader (`systems.chain_file`) and the animation
(`output.animation`) share.

- `make_parser`: a `Parser` whose package map knows the robot-description packages
  installed with pip (`installed_packages`: `example-robot-data`, whose URDFs name their
  meshes `package://example-robot-data/...`) and the scenario's `arm.packages`;
- `parse_into`: the file (a path, or a package:// / model:// / file:// URL) parsed into a
  plant, Drake's parse errors raised as one-line `ModelFileError`s, and the warnings of
  tags Drake ignores (a URDF's `safety_controller`, for instance) collected instead of
  printed: the loaders list them with what else of the file the arm does not use;
- `resolve`: the file a path or URL names.
"""

from __future__ import annotations

import importlib.metadata
import logging
import os
import re
from pathlib import Path

from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from fjr_drake.errors import ModelFileError

__all__ = [
    "URL_SCHEMES",
    "installed_packages",
    "is_url",
    "make_parser",
    "parse_into",
    "resolve",
]

URL_SCHEMES = ("package://", "model://", "file://")
#: Registry packages whose robot descriptions `package://NAME/...` URLs may name: the
#: distribution and where its share folder (with its package.xml) is installed.
_DISTRIBUTIONS = {"example-robot-data": "cmeel.prefix/share/example-robot-data"}
#: Drake's warning for a tag it reads past: "... The tag 'X' found as a child of 'Y' is
#: currently unsupported and will be ignored."
_IGNORED_TAG = re.compile(
    r"The tag '([^']+)' found as a child of '([^']+)' is currently unsupported"
)
#: Drake's other warnings for what a URDF gives and MultibodyPlant leaves out (example-robot-
#: data's xarm7.urdf, z1.urdf and kinova.urdf carry all three), and the key each is counted
#: under: a joint's dynamics friction, a transmission's gear ratio (the package's motor
#: inertia is the reflected one, arm.motor_inertia), a transmission on a fixed joint.
_IGNORED_VALUES = (
    (re.compile(r"non-zero value for the 'friction' attribute"), "<dynamics friction> of <joint>"),
    (re.compile(r"contains a mechanicalReduction element"), "<mechanicalReduction> of <actuator>"),
    (re.compile(r"Skipping transmission since it's attached to a fixed joint"),
     "<transmission> of a fixed joint"),
)  # fmt: skip


def installed_packages() -> dict[str, str]:
    """{package name: folder} of the robot-description packages installed with pip
    (`example-robot-data`), so that their `package://` URLs resolve."""
    out = {}
    for dist, share in _DISTRIBUTIONS.items():
        try:
            folder = Path(importlib.metadata.distribution(dist).locate_file(share))
        except importlib.metadata.PackageNotFoundError:
            continue
        if (folder / "package.xml").is_file():
            out[dist] = str(folder)
    return out


def is_url(source: str) -> bool:
    return os.fspath(source).startswith(URL_SCHEMES)


def make_parser(plant, scene_graph=None, packages=None) -> Parser:
    """A parser for `plant` (and `scene_graph`) that resolves the installed packages'
    and `packages`' (the scenario's {name: folder}) URLs."""
    parser = Parser(plant) if scene_graph is None else Parser(plant, scene_graph)
    known = parser.package_map()
    for name, path in {**installed_packages(), **dict(packages or {})}.items():
        if not known.Contains(str(name)):
            known.Add(str(name), str(path))
    return parser


class _IgnoredTags(logging.Filter):
    """Collects (and hides) Drake's warnings of ignored tags and values while a file is
    parsed."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: dict[str, int] = {}

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        match = _IGNORED_TAG.search(message)
        if match is not None:
            key = f"<{match.group(1)}> of <{match.group(2)}>"
        else:
            key = next((k for pattern, k in _IGNORED_VALUES if pattern.search(message)), None)
            if key is None:
                return True
        self.tags[key] = self.tags.get(key, 0) + 1
        return False


def parse_into(plant: MultibodyPlant, scene_graph, source, packages=None, ignored=None) -> list:
    """Parse the model file `source` into the unfinalized `plant` (and `scene_graph`, or
    None: no geometry, and Drake does not read the meshes); returns its model instances.
    `ignored`, a dict, receives {"<tag> of <parent>": count} of the tags Drake ignored.
    Drake's parse errors are raised as ModelFileError."""
    source = os.fspath(source)
    parser = make_parser(plant, scene_graph, packages)
    hidden = _IgnoredTags()
    logger = logging.getLogger("drake")
    logger.addFilter(hidden)
    try:
        if is_url(source):
            return parser.AddModels(url=source)
        if not Path(source).is_file():
            raise ModelFileError(f"model file not found: {source} (arm.model)")
        return parser.AddModels(source)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelFileError(f"{source}: Drake's parser refused the file: {first}") from None
    finally:
        logger.removeFilter(hidden)
        if ignored is not None:
            ignored.update(hidden.tags)


def resolve(source: str, packages=None) -> str:
    """The file `source` (a path or URL) names."""
    source = os.fspath(source)
    if not is_url(source):
        return str(Path(source).resolve())
    if source.startswith("file://"):
        return source[len("file://") :]
    try:
        return make_parser(MultibodyPlant(0.0), None, packages).package_map().ResolveUrl(source)
    except RuntimeError as exc:
        raise ModelFileError(f"{source}: cannot resolve the URL (arm.model): {exc}") from None
