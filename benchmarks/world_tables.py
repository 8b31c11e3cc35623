"""How long loading a world takes: the first build (cold, nothing cached), a load from the on-disk cache of
computed tables (a later process on the same machine) and a second load in the same process.

    python benchmarks/world_tables.py                        # a few worlds of each table source
    python benchmarks/world_tables.py --worlds 18_10 oasis_14_02 --repeats 3
    python benchmarks/world_tables.py --all                  # every shipped world (minutes)

Prints a markdown table: per world its table source, occluded cells, the time of the computed next-hop rule it
would use and of the lab visibility rule alone, the cold build of the whole ``World`` (tables, waypoints, lookup,
LOS candidates, plus writing the cache entry), the load from the on-disk cache (``cellworld.table_cache``) and the in-process second
``World.load``; best of ``--repeats``. The on-disk cache used is a temporary directory, removed afterwards (the
user's cache is neither read nor written).
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time

import torch

from cellworld import World, lab_tables, list_worlds
from cellworld.world import (CONNECTION_PATTERN, _load_world, _world_index, computed_rule, grid_coordinates,
                             lab_cell_locations)

#: the reference worlds of each source plus the most occluded world (18_10, 253 cells)
DEFAULT = ["21_05", "clump01_05", "00_00", "00_09", "10_05", "18_10", "oasis_14_02", "tunnel1"]


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _loads(name: str, repeats: int) -> tuple[float, float, float, str]:
    """Best cold build, cached load and in-process second load of world ``name`` (a fresh cache dir per repeat)."""
    cold = cached = second = float("inf")
    for _ in range(repeats):
        root = tempfile.mkdtemp(prefix="micebench-bench-")
        os.environ["MICEBENCH_CACHE_DIR"] = root
        try:
            _load_world.cache_clear()
            t0 = time.perf_counter()
            source = World.load(name).tables_source
            t1 = time.perf_counter()
            _load_world.cache_clear()
            World.load(name)
            t2 = time.perf_counter()
            World.load(name)
            t3 = time.perf_counter()
        finally:
            shutil.rmtree(root, ignore_errors=True)
        cold, cached, second = min(cold, t1 - t0), min(cached, t2 - t1), min(second, t3 - t2)
    return cold, cached, second, source


def measure(name: str, repeats: int) -> dict:
    occluded = torch.zeros(331, dtype=torch.bool)
    occluded[_world_index()["occlusions"][name]] = True
    coords, locations = grid_coordinates(), lab_cell_locations()
    cold, cached, second, source = _loads(name, repeats)
    rule = computed_rule(name)
    return {"world": name, "source": source, "occluded": int(occluded.sum()),
            "next_hop_s": _best(lambda: lab_tables.next_hop_table(coords, locations, occluded, CONNECTION_PATTERN,
                                                                  rule), repeats),
            "visibility_s": _best(lambda: lab_tables.cell_visibility(locations, occluded), repeats),
            "cold_s": cold, "cached_s": cached, "second_s": second}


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
          "(timed for original worlds too); cold: the whole World, nothing cached (writes the cache entry); "
          "cached: from the on-disk cache, in-process cache cleared (what a later process pays, less its imports); second: World.load again in the same process")
    print("| world | source | occluded | next hop [s] | visibility [s] | cold [s] | cached [s] | second [s] |")
    print("|---|---|---|---|---|---|---|---|")
    rows = []
    for name in worlds:
        r = measure(name, args.repeats)
        rows.append(r)
        print(f"| {r['world']} | {r['source']} | {r['occluded']} | {r['next_hop_s']:.3f} | {r['visibility_s']:.3f} "
              f"| {r['cold_s']:.3f} | {r['cached_s']:.3f} | {r['second_s']:.6f} |", flush=True)
    for key, what in (("cold_s", "cold build"), ("cached_s", "cached load")):
        slowest = max(rows, key=lambda r: r[key])
        print(f"slowest {what}: {slowest['world']} {slowest[key]:.2f} s")


if __name__ == "__main__":
    main()
