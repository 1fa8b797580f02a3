"""Every explicit float tolerance in the tests says why it is what it is (tests/float_bounds.py):
a ``# tol:`` comment on its line, on the line above, or anywhere in the block of comment lines
that ends on the line above (a justification longer than a line)."""

import re
from pathlib import Path

TESTS = Path(__file__).parent
# a keyword argument atol=/rtol=/abs=/rel= with a value (not "==", not a bare name such as rel = path)
_TOL = re.compile(r"[(,]\s*(?:atol|rtol|abs|rel)\s*=(?!=)")
_NOTE = "# " + "tol:"  # split, so this file's own lines do not count as justified ones


def _unjustified(path: Path, root: Path = TESTS.parent) -> list[str]:
    """"FILE:LINE: code" for each line with an explicit tolerance and no "# tol:" comment on it,
    on the line above or in the comment lines just above."""
    lines = path.read_text(encoding="utf-8").splitlines()
    bad = []
    for i, line in enumerate(lines):
        code = line.split("#", 1)[0]
        if not _TOL.search(code) or _NOTE in line or (i and _NOTE in lines[i - 1]):
            continue
        j = i - 1  # the comment-only lines just above
        while j >= 0 and lines[j].lstrip().startswith("#") and _NOTE not in lines[j]:
            j -= 1
        if not (j >= 0 and lines[j].lstrip().startswith("#") and _NOTE in lines[j]):
            bad.append(f"{path.relative_to(root)}:{i + 1}: {line.strip()}")
    return bad


def test_every_explicit_tolerance_has_a_tol_comment():
    files = sorted(TESTS.rglob("*.py")) + sorted((TESTS.parent / "benchmarks" / "peers").glob("test_*.py"))
    bad = [b for f in files for b in _unjustified(f)]
    assert not bad, "tolerances without a '# tol:' comment on the line or just above:\n" + "\n".join(bad)


def test_the_scanner_sees_a_tolerance_and_its_comment(tmp_path):
    p = tmp_path / "t.py"
    p.write_text("x = approx(1.0, " + "rel=1e-3)\n" + _NOTE + " why\ny = approx(1.0, " + "abs=2)\nrel = 3\n"
                 + _NOTE + " a long\n# reason\nz = approx(1.0, " + "abs=2)\n"  # justified by a comment block
                 + _NOTE + " not this\nw = 1\nv = approx(1.0, " + "abs=2)\n")  # code between: not justified
    assert [b.split(": ", 1)[1] for b in _unjustified(p, tmp_path)] == [
        "x = approx(1.0, " + "rel=1e-3)", "v = approx(1.0, " + "abs=2)"]

