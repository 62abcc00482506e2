"""The arm catalog (issue 29): every fixed-base arm of example-robot-data and pybullet_data that
tests/regression/catalog.py lists, on its small Cartesian move, with every controller; prints a
Markdown table (robot, joints, what the loader adapted, each controller's Σ‖e_pos‖ / Σ‖e_ori‖).

    python experiments/catalog.py [--jobs 2] > docs/catalog-table.md
"""

from __future__ import annotations

import argparse
import logging
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

CONTROLLERS = ["osc", "hierarchical_ik", "kinematic_mpc", "dynamic_mpc"]


def run(robot: str) -> tuple[str, int, list[str], dict]:
    from hmpc_cli import api
    from tests.regression.catalog import catalog_scenario

    notes: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            text = record.getMessage()
            text = text.split(": ", 1)[1] if text.startswith("/") else text  # drop the URDF's path
            if text not in notes:
                notes.append(text)

    handler = Keep(level=logging.WARNING)
    logging.getLogger("hmpc").addHandler(handler)
    result = api.run(catalog_scenario(robot), controllers=CONTROLLERS)
    n = next(iter(result.rollouts.values())).q.shape[1]
    figures = {row["controller"]: row for row in result.metrics.to_dict("records")}
    logging.getLogger("hmpc").removeHandler(handler)
    return robot, n, notes, figures


def main() -> None:
    from tests.regression.catalog import CATALOG

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    print("| robot | joints | the loader adapted | " + " | ".join(CONTROLLERS) + " |")
    print("|---|---|---|" + "---|" * len(CONTROLLERS))
    with ProcessPoolExecutor(args.jobs) as pool:
        for robot, n, notes, figures in pool.map(run, CATALOG):
            cells = []
            for c in CONTROLLERS:
                m = figures[c]
                flag = " **fault**" if m["velocity_fault"] else ""
                flag += f" {m['solver_failures']} failed QPs" if m["solver_failures"] else ""
                cells.append(
                    f"{m['accumulated_position_error_m']:.4g} / {m['accumulated_orientation_error_rad']:.4g}{flag}"
                )
            adapted = "; ".join(note[:160] for note in notes) or "–"
            print(f"| {robot} | {n} | {adapted} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
