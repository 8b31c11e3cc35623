"""How long building a world's tables takes (the first ``World.load`` of a world in a process).

    python benchmarks/world_tables.py                        # a few worlds of each table source
    python benchmarks/world_tables.py --worlds 18_10 oasis_14_02 --repeats 3
    python benchmarks/world_tables.py --all                  # every shipped world (minutes)

Prints a markdown table: per world its table source, occluded cells, the time of the lab next-hop rule, the lab
visibility rule and the whole uncached build (tables, waypoints, lookup, LOS candidates); best of ``--repeats``.
Later loads in the same process are cached (``World.load``), so only this first build is ever paid.
"""
from __future__ import annotations

import argparse
import time

import torch

from cellworld import lab_tables, list_worlds
from cellworld.world import CONNECTION_PATTERN, _load_world, _world_index, grid_coordinates, lab_cell_locations

#: the reference worlds of each source plus the most occluded world (18_10, 253 cells)
DEFAULT = ["21_05", "clump01_05", "00_00", "00_09", "10_05", "18_10", "oasis_14_02", "tunnel1"]


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def measure(name: str, repeats: int) -> dict:
    occluded = torch.zeros(331, dtype=torch.bool)
    occluded[_world_index()["occlusions"][name]] = True
    coords, locations = grid_coordinates(), lab_cell_locations()
    source = _load_world.__wrapped__(name).tables_source
    rule = "locations" if source == "approximated" else "coordinates"
    return {"world": name, "source": source, "occluded": int(occluded.sum()),
            "next_hop_s": _best(lambda: lab_tables.next_hop_table(coords, locations, occluded, CONNECTION_PATTERN,
                                                                  rule), repeats),
            "visibility_s": _best(lambda: lab_tables.cell_visibility(locations, occluded), repeats),
            "build_s": _best(lambda: _load_world.__wrapped__(name), repeats)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worlds", nargs="+", default=DEFAULT)
    ap.add_argument("--all", action="store_true", help="every shipped world")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    worlds = list_worlds() if args.all else args.worlds
    print(f"threads={args.threads}, best of {args.repeats}; next hop / visibility: the rule alone "
          "(timed for original worlds too), build: the whole uncached World")
    print("| world | source | occluded | next hop [s] | visibility [s] | build [s] |")
    print("|---|---|---|---|---|---|")
    rows = []
    for name in worlds:
        r = measure(name, args.repeats)
        rows.append(r)
        print(f"| {r['world']} | {r['source']} | {r['occluded']} | {r['next_hop_s']:.3f} | {r['visibility_s']:.3f} "
              f"| {r['build_s']:.3f} |", flush=True)
    slowest = max(rows, key=lambda r: r["build_s"])
    print(f"slowest build: {slowest['world']} {slowest['build_s']:.2f} s")


if __name__ == "__main__":
    main()
