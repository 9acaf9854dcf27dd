"""Standard MPC on map 160 through the Python API (same as standard_mpc.toml)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from emcsim import load_scenario, run_episode
from emcsim.experiments.report import Report


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``--episodes`` episodes and print the table."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    sc = load_scenario(Path(__file__).with_suffix(".toml"))
    results = [run_episode(sc, seed=s) for s in range(args.seed, args.seed + args.episodes)]
    print(Report(sc, results).table())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
