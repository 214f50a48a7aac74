"""Prints the README's speed table from criterion's saved estimates.

    cargo bench --bench planner && python3 benches/readme_table.py

Reads target/criterion/plan/<variant>_K<k>/<N>/new/estimates.json (median).
"""

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "target" / "criterion"
PAPER = {
    (20, 100): 0.24,
    (20, 1000): 0.33,
    (20, 10000): 1.11,
    (20, 100000): 10.37,
    (10, 1000): 0.16,
    (50, 1000): 2.30,
    (100, 1000): 9.22,
}
GRID = [(20, 100), (20, 1000), (20, 10000), (20, 100000), (10, 1000), (50, 1000), (100, 1000)]
VARIANTS = ["default", "clarabel_sparse", "clarabel_condensed"]


def median_ms(group: str, bench: str, param: int) -> float | None:
    # criterion turns "a/b" ids into "a_b" directories
    p = ROOT / group / bench.replace("/", "_") / str(param) / "new" / "estimates.json"
    if not p.exists():
        return None
    return json.loads(p.read_text())["median"]["point_estimate"] / 1e6


def fmt(v: float | None) -> str:
    return "n/a" if v is None else (f"{v:.3f}" if v < 10 else f"{v:.1f}")


def main() -> int:
    rows = [
        "| K | N | ours, default (ms) | every QP by Clarabel, sparse (ms) | every QP by Clarabel, condensed (ms) "
        "| paper, MATLAB (ms) | paper / ours |",
        "|---|---|---|---|---|---|---|",
    ]
    for k, n in GRID:
        vals = [median_ms("plan", f"{v}/K{k}", n) for v in VARIANTS]
        paper = PAPER[(k, n)] * 1e3
        ratio = "n/a" if vals[0] is None else f"{paper / vals[0]:.0f}x"
        rows.append(f"| {k} | {n} | " + " | ".join(fmt(v) for v in vals) + f" | {paper:.0f} | {ratio} |")
    rows.append("")
    rows.append(
        "| N | cost + gradient, fast (us) | literal per-particle sum (us) | ratio | scatter pass (us) "
        "| MAP estimate (us) |"
    )
    rows.append("|---|---|---|---|---|---|")

    def us(v):
        return "n/a" if v is None else f"{v * 1e3:.1f}"

    for n in [100, 1000, 10000, 100000]:
        f = median_ms("cost", "fast_gradient", n)
        r = median_ms("cost", "reference_gradient", n)
        s = median_ms("cost", "scatter_pass", n)
        m = median_ms("cost", "map_estimate", n)
        ratio = "n/a" if f is None or r is None else f"{r / f:.0f}x"
        rows.append(f"| {n} | {us(f)} | {us(r)} | {ratio} | {us(s)} | {us(m)} |")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
