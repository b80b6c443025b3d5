"""The YAML input files: every problem is one line naming the file (and the line)."""

from __future__ import annotations

import pytest

from fjr_drake.errors import InputFileError
from fjr_drake.scenario.scenario import load_scenario
from fjr_drake.scenario.uncertainty import load_uncertainty, uncertainty_from_yaml


def _one_line(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


@pytest.mark.parametrize("load", [load_scenario, load_uncertainty])
def test_syntax_errors_empty_files_and_directories_are_one_line(tmp_path, load):
    bad = tmp_path / "bad.yaml"
    bad.write_text("t_end: 1.0\nmass: [1\n")
    with pytest.raises(InputFileError) as exc:
        load(bad)
    assert _one_line(exc).startswith(f"{bad}:3:1: YAML syntax error: expected ',' or ']'")
    assert "from line 2" in str(exc.value)

    empty = tmp_path / "empty.yaml"
    empty.write_text("# nothing but a comment\n")
    with pytest.raises(InputFileError, match="the file is empty") as exc:
        load(empty)
    assert _one_line(exc).startswith(f"{empty}:")

    listed = tmp_path / "list.yaml"
    listed.write_text("- 1\n- 2\n")
    with pytest.raises(InputFileError, match=r":1: expected YAML `key: value` lines, got a list"):
        load(listed)

    with pytest.raises(IsADirectoryError, match="is a directory"):
        load(tmp_path)
    with pytest.raises(FileNotFoundError, match="not found"):
        load(tmp_path / "missing.yaml")

    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(InputFileError, match="not a YAML text file"):
        load(binary)


@pytest.mark.parametrize(
    ("text", "missing"),
    [
        ("mass: !Gaussian {mean: 1.0}\n", "stddev"),
        ("stiffness: !Uniform {max: 3.0}\n", "min"),
        ("damping: !Uniform {}\n", "min and max"),
        ("motor_inertia: !Deterministic {}\n", "value"),
    ],
)
def test_a_distribution_must_give_all_its_fields(tmp_path, text, missing):
    """Drake's loader would fill them in from the default (stddev 0, min of the default)."""
    path = tmp_path / "u.yaml"
    path.write_text("min_factor: 0.05\n" + text)
    with pytest.raises(InputFileError, match=f"is missing {missing} ") as exc:
        load_uncertainty(path)
    assert _one_line(exc).startswith(f"{path}:2: uncertainty.")
    with pytest.raises(ValueError, match=f"is missing {missing} "):
        uncertainty_from_yaml(text)


def test_complete_distributions_still_load(tmp_path):
    path = tmp_path / "u.yaml"
    path.write_text(
        "mass: !Gaussian {mean: 1.0, stddev: 0.1}\nstiffness: !Uniform {min: 0.9, max: 1.1}\n"
        "motor_inertia: !Deterministic {value: 1.05}\ndamping: 1.2\n"
    )
    model = load_uncertainty(path)
    assert (
        model.describe()
        == "mass N(1, 0.1), stiffness U[0.9, 1.1], motor_inertia = 1.05, damping = 1.2"
    )


def test_a_bad_value_names_the_file_and_key(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("t_end: soon\n")
    with pytest.raises(InputFileError, match="key 't_end'") as exc:
        load_scenario(path)
    assert _one_line(exc).startswith(f"{path}: ")
