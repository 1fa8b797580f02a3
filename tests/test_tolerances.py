"""Every explicit float tolerance in the tests says why it is what it is (tests/float_bounds.py):
a ``# tol:`` comment on its line or the line above."""

import re
from pathlib import Path

TESTS = Path(__file__).parent
# a keyword argument atol=/rtol=/abs=/rel= with a value (not "==", not a bare name such as rel = path)
_TOL = re.compile(r"[(,]\s*(?:atol|rtol|abs|rel)\s*=(?!=)")
_NOTE = "# " + "tol:"  # split, so this file's own lines do not count as justified ones


def _unjustified(path: Path, root: Path = TESTS.parent) -> list[str]:
    """"FILE:LINE: code" for each line with an explicit tolerance and no "# tol:" comment."""
    lines = path.read_text(encoding="utf-8").splitlines()
    bad = []
    for i, line in enumerate(lines):
        code = line.split("#", 1)[0]
        if _TOL.search(code) and _NOTE not in line and not (i and _NOTE in lines[i - 1]):
            bad.append(f"{path.relative_to(root)}:{i + 1}: {line.strip()}")
    return bad


def test_every_explicit_tolerance_has_a_tol_comment():
    files = sorted(TESTS.rglob("*.py")) + sorted((TESTS.parent / "benchmarks" / "peers").glob("test_*.py"))
    bad = [b for f in files for b in _unjustified(f)]
    assert not bad, "tolerances without a '# tol:' comment on the line or the line above:\n" + "\n".join(bad)


def test_the_scanner_sees_a_tolerance_and_its_comment(tmp_path):
    p = tmp_path / "t.py"
    p.write_text("x = approx(1.0, " + "rel=1e-3)\n" + _NOTE + " why\ny = approx(1.0, " + "abs=2)\nrel = 3\n")
    assert [b.split(": ", 1)[1] for b in _unjustified(p, tmp_path)] == ["x = approx(1.0, rel=1e-3)"]

