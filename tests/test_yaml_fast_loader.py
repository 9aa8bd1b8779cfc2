"""libyaml-backed strict loader against the pure-Python strict loader (the reference):
same data for imucal's files, the same refusals for hostile text."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from imucal.errors import SchemaError
from imucal.io import yamlfile
from imucal.io.yamlfile import MAX_YAML_ALIASES, MAX_YAML_DEPTH, load_yaml_text

pytestmark = pytest.mark.skipif(not yamlfile._HAVE_LIBYAML, reason="PyYAML without libyaml")

ROOT = Path(__file__).resolve().parents[1]


def _pure(text: str) -> object:
    loader = yamlfile._StrictLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def _bomb(levels: int) -> str:
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]")
    return "\n".join(lines) + "\n"


def test_same_data_as_the_pure_python_loader() -> None:
    files = sorted(ROOT.glob("sample_logs/**/*.yaml"))
    assert files
    for path in files:
        text = path.read_text(encoding="utf-8")
        assert load_yaml_text(text) == _pure(text) == yaml.safe_load(text), path


def test_anchors_within_the_bounds_are_kept() -> None:
    text = _bomb(4) + "b: &r [1, *r]\n"  # 10**5 leaves, a recursive anchor
    data = load_yaml_text(text)
    reference = _pure(text)
    assert isinstance(data, dict) and isinstance(reference, dict)
    assert data["a4"] == reference["a4"]
    assert data["b"][1] is data["b"]


@pytest.mark.parametrize(
    "text, message",
    [
        (_bomb(9), "aliases"),
        ("x: &a 1\n" + "".join(f"y{i}: *a\n" for i in range(MAX_YAML_ALIASES + 1)), "aliases"),
        ("x: " + "[" * (MAX_YAML_DEPTH + 1) + "]" * (MAX_YAML_DEPTH + 1) + "\n", "nested deeper"),
        ("x: " + "[" * 20000 + "]" * 20000 + "\n", "nested deeper"),
        ("".join("  " * i + f"k{i}:\n" for i in range(MAX_YAML_DEPTH + 1)) + "  " * 66 + "v\n",
         "nested deeper"),
        ("a: 1\nb: 2\na: 3\n", "given twice"),
        ("? [1, 2]\n: 3\n", "plain name"),
        ("!!python/object:os.system {}\n", "not valid YAML"),
        ("a: [1, 2\n", "not valid YAML"),
    ],
    ids=["bomb", "1001-aliases", "65-flow", "20000-flow", "65-block", "duplicate", "list-key",
         "tag", "unclosed"],
)  # fmt: skip
def test_same_refusals(text: str, message: str) -> None:
    with pytest.raises(SchemaError, match=message) as fast:
        load_yaml_text(text)
    with pytest.raises(yaml.YAMLError) as pure:
        _pure(text)
    assert str(getattr(pure.value, "problem", "")).split(" ")[0] in str(fast.value)
    assert "line" in str(fast.value)


def test_depth_at_the_bound_is_accepted() -> None:
    text = "x: " + "[" * (MAX_YAML_DEPTH - 1) + "]" * (MAX_YAML_DEPTH - 1) + "\n"
    assert load_yaml_text(text) == _pure(text)
