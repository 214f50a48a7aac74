"""Runs two builds of `examples/filter_step` alternately and prints the
median and least time per step of each, and their ratio (one machine, one
run: the fair comparison on a shared, noisy machine).

    cargo build --release --example filter_step   # in each checkout
    python benches/alternate.py OLD_BINARY NEW_BINARY 100000 100 0.5 --parallel

The arguments after the two binaries go to both (particles, steps,
ess_threshold, --parallel, --unicycle); the fingerprints must agree.
"""

from __future__ import annotations

import statistics
import subprocess
import sys


def main() -> None:
    old, new, *args = sys.argv[1:]
    times: dict[str, list[float]] = {old: [], new: []}
    prints = set()
    for _ in range(10):
        for binary in (old, new):
            words = subprocess.run([binary, *args], capture_output=True, text=True, check=True).stdout.split()
            times[binary].append(float(words[words.index("ms") - 1]))
            prints.add(words[-1])
    o, n = statistics.median(times[old]), statistics.median(times[new])
    print(
        f"{' '.join(args)}: median {o:.3f} -> {n:.3f} ms ({n / o:.3f}x), "
        f"least {min(times[old]):.3f} -> {min(times[new]):.3f} ms, fingerprints {'agree' if len(prints) == 1 else 'DIFFER'}"
    )


if __name__ == "__main__":
    main()
