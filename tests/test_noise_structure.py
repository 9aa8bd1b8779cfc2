"""Structure of the noise package after its split (issue #13): old names, function length.

``imucal.noise.model`` held the whole noise fit until it was split into ``terms``,
``results``, ``solvers``, ``problem``, ``adequacy`` and ``selection``; every name it
defined must still be importable from it (callers and scripts use them), as the very
object its new module defines. And a function should fit on a screen: no function of
``imucal/noise`` or ``imucal/simulate/multipos.py`` exceeds 60 body lines (docstring not
counted), except the numba kernels, which are kept as they compile.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import imucal.noise.model as model

ROOT = Path(__file__).resolve().parents[1]

#: Every module-level name imucal/noise/model.py defined before the split (df7bab0),
#: with the module that defines it now.
FORMER_NAMES = {
    "terms": (
        "FLICKER_FACTOR",
        "GM_PEAK_RATIO",
        "GM_PEAK_TAU_RATIO",
        "IEEE_TERMS",
        "GM_TERMS",
        "ALL_TERMS",
        "ieee_shape",
        "gauss_markov_avar_continuous",
        "gauss_markov_avar_discrete",
    ),
    "results": (
        "TermEstimate",
        "GaussMarkovEstimate",
        "TangentReadings",
        "Adequacy",
        "NoiseFit",
        "tangent_readings",
    ),
    "solvers": ("_nnls", "_nnls_stack", "_Solution", "_box_least_squares"),
    "problem": (
        "_Problem",
        "_n_gm",
        "_linear_start",
        "_linear_starts",
        "_tau_c_grid",
        "_fit",
        "_theta_dict",
        "_start_without",
    ),
    "adequacy": (
        "ADEQUACY_FAIL_FRACTION",
        "TAIL_1SIGMA",
        "TAIL_3SIGMA",
        "_tail",
        "adequacy",
        "expected_within",
        "upper_bounds",
    ),
    "selection": (
        "KEEP_DCHI2",
        "KEEP_SIGMA",
        "MIN_SHARE",
        "PREREQUISITE",
        "_gm_at_edge",
        "_shares",
        "_failing",
        "_ordered",
        "_edge_reason",
        "_select",
    ),
    "model": ("CORRELATION_FACTOR", "SELECTION_CORRELATION", "fit_noise", "FloatArray"),
}

#: Compiled (numba) kernels, kept as they are: their loops are one function each.
KERNELS = {"robust_kernel.py:_kth_pairs", "scan_kernel.py:window_moments"}
MAX_BODY_LINES = 60


@pytest.mark.parametrize("module_name", sorted(FORMER_NAMES))
def test_former_model_names_still_importable(module_name: str) -> None:
    home = importlib.import_module(f"imucal.noise.{module_name}")
    for name in FORMER_NAMES[module_name]:
        assert hasattr(model, name), f"imucal.noise.model lost {name}"
        assert getattr(model, name) is getattr(home, name), name
        assert name in model.__all__, name


def _body_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines from the first statement after the docstring to the function's end."""
    body = node.body
    first = body[0]
    if (
        len(body) > 1
        and isinstance(first, ast.Expr)
        and isinstance(first.value, ast.Constant)
        and isinstance(first.value.value, str)
    ):
        first = body[1]
    assert node.end_lineno is not None
    return node.end_lineno - first.lineno + 1


def _long_functions(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [
        f"{path.name}:{node.name} ({_body_lines(node)} lines)"
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        and _body_lines(node) > MAX_BODY_LINES
        and f"{path.name}:{node.name}" not in KERNELS
    ]


def test_body_lines_counted_as_the_issue_counts(tmp_path: Path) -> None:
    source = 'def f():\n    """Doc.\n\n    More."""\n    a = 1\n    return a\n'
    node = ast.parse(source).body[0]
    assert isinstance(node, ast.FunctionDef)
    assert _body_lines(node) == 2
    probe = tmp_path / "probe.py"
    probe.write_text(
        "def short():\n"
        + "    x = 1\n" * MAX_BODY_LINES
        + "def long():\n"
        + "    x = 1\n" * (MAX_BODY_LINES + 1),
        encoding="utf-8",
    )
    assert _long_functions(probe) == [f"probe.py:long ({MAX_BODY_LINES + 1} lines)"]


def test_functions_fit_on_a_screen() -> None:
    files = sorted((ROOT / "imucal" / "noise").glob("*.py"))
    files.append(ROOT / "imucal" / "simulate" / "multipos.py")
    long = [entry for path in files for entry in _long_functions(path)]
    assert not long, f"functions over {MAX_BODY_LINES} body lines: {long}"
