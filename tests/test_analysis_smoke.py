"""Smoke tests of the analysis scripts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

# ``analysis`` is a top-level folder of the repository; pyproject's pytest ``pythonpath``
# puts the root on sys.path.
from analysis import theory_sampling


def test_theory_sampling_writes_png_and_table(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "t.png"
    assert theory_sampling.main(["--reps", "300", "--max-m", "60", "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.png"], "no temp file left"
    text = capsys.readouterr().out
    rows = [line.split() for line in text.splitlines() if line.strip()[:1].isdigit()]
    assert [int(r[0]) for r in rows] == [1, 2, 5, 10, 20, 50]
    assert "wrote" in text


def test_theory_sampling_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert theory_sampling.main(["--reps", "200", "--max-m", "5", "--gamma", "0.2",
                                 "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["M"] == [1, 2, 3, 4, 5]
    c_min, c_max = res["c_min"], res["c_max"]
    for i, m in enumerate(res["M"]):
        assert res["uniform"]["theory"][i] == pytest.approx((c_max - c_min) / (m + 1) + c_min)
        p = 0.8**m
        assert res["corridor"]["theory"][i] == pytest.approx(p * c_max + (1 - p) * c_min)
        for key in ("uniform", "corridor"):
            assert c_min <= res[key]["mean"][i] <= c_max
            assert res[key]["se"][i] >= 0
    # The running minimum cannot increase with M.
    for key in ("uniform", "corridor"):
        means = res[key]["mean"]
        assert all(b <= a for a, b in zip(means, means[1:], strict=False))


@pytest.mark.parametrize("argv", [["--reps", "0"], ["--gamma", "1.5"], ["--K", "1"],
                                  ["--seed", "-3"]])
def test_theory_sampling_rejects_bad_arguments(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as info:
        theory_sampling.main(argv)
    assert info.value.code == 2
