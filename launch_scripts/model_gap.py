"""`python -m launch_scripts.model_gap`: the agent-vs-exact model gap as a table.

The computation is :mod:`fish_system.model_gap`.
"""

from __future__ import annotations

from fish_system.model_gap import gap_table


def main() -> None:
    """Print the gap table of :func:`fish_system.model_gap.gap_table`."""
    print("f [Hz] bias [rad] | exact u, v, r (beat-averaged) | agent u, v, r | diff | ripple")
    for row in gap_table():
        e, a, rp = row["exact"], row["agent"], row["ripple"]
        d = e - a
        print(
            f"{row['f']:4.1f} {row['bias']:6.3f} | {e[0]:.4f} {e[1]:+.4f} {e[2]:+.4f} | "
            f"{a[0]:.4f} {a[1]:+.4f} {a[2]:+.4f} | {d[0]:+.5f} {d[1]:+.5f} {d[2]:+.5f} | "
            f"{rp[0]:.4f} {rp[1]:.4f} {rp[2]:.3f}"
        )


if __name__ == "__main__":
    main()
