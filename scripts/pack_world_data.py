"""Pack the original cellworld_data JSON files into the compact package data of `cellworld/data/`.

Run once by maintainers (needs a copy of germanespinosa/cellworld_data laid out as a CELLWORLD_CACHE tree):

    python scripts/pack_world_data.py <path to the cellworld_data copy>

Writes
* ``worlds.json``: {world name: sorted occluded cell ids} for every hexagonal world, the shipped spawn lists and
  the lab's canonical cell locations (exact float64, the inputs of ``cellworld.lab_tables``);
* ``<world>.npz`` for the worlds whose original tables ship (``ORIGINAL``): the next-hop table
  (``next_hop[src, dst]`` = next cell id, int16) and the cell visibility graph (``visibility[a, b]``, bit-packed
  along b);
* ``tests/data/lab_tables/<world>.npz`` for every world with published tables in the source tree: the same next
  hops and visibility, the fixtures that tests/test_lab_tables.py checks the computed rules against and that
  tests/test_import_tables.py writes back out in the lab's JSON formats to test the import.

Users do not run this: to use the lab's published tables of further worlds, ``python -m cellworld.import_tables``
checks them and stores them in the world-table cache (docs/ENVIRONMENT.md §Other worlds).
"""
import json
import pathlib
import sys

import numpy as np

if len(sys.argv) != 2:
    sys.exit("usage: python scripts/pack_world_data.py <path to a cellworld_data copy (a CELLWORLD_CACHE tree)>")
src = pathlib.Path(sys.argv[1])
out = pathlib.Path(__file__).resolve().parents[1] / "cellworld" / "data"
out.mkdir(parents=True, exist_ok=True)

config = json.loads((src / "world_configuration" / "hexagonal").read_text())
coords = np.array([[c["x"], c["y"]] for c in config["cell_coordinates"]], dtype=np.int64)
index = {tuple(c): i for i, c in enumerate(coords.tolist())}

worlds, spawns = {}, {}
for f in sorted((src / "cell_group").glob("hexagonal.*.occlusions")):
    worlds[f.name[len("hexagonal."):-len(".occlusions")]] = sorted(json.loads(f.read_text()))
for f in sorted((src / "cell_group").glob("hexagonal.*.spawn_locations")):
    spawns[f.name[len("hexagonal."):-len(".spawn_locations")]] = sorted(json.loads(f.read_text()))
implementation = json.loads((src / "world_implementation" / "hexagonal.canonical").read_text())
locations = [[c["x"], c["y"]] for c in implementation["cell_locations"]]
(out / "worlds.json").write_text(json.dumps({"occlusions": worlds, "spawn_locations": spawns,
                                             "cell_locations": locations}, separators=(",", ":")))

#: worlds whose published tables ship in the package (21_05: the paper's; clump01_05: no computed rule reproduces it)
ORIGINAL = ("21_05", "clump01_05")
n = len(coords)


def lab_tables(world: str) -> dict:
    """The lab's next-hop table (int16 cell ids; src itself for the move (0, 0)) and packed visibility graph."""
    astar = json.loads((src / "paths" / f"hexagonal.{world}.astar").read_text())
    next_hop = np.empty((n, n), dtype=np.int16)
    for i, m in enumerate(astar["moves"]):
        s, d = divmod(i, n)
        next_hop[s, d] = index.get((coords[s, 0] + m["x"], coords[s, 1] + m["y"]), s)
    visibility = np.zeros((n, n), dtype=bool)
    for a, ids in enumerate(json.loads((src / "graph" / f"hexagonal.{world}.cell_visibility").read_text())):
        visibility[a, ids] = True
    return {"next_hop": next_hop, "visibility": np.packbits(visibility, axis=1)}


fixtures = out.parents[1] / "tests" / "data" / "lab_tables"
fixtures.mkdir(parents=True, exist_ok=True)
for f in sorted((src / "paths").glob("hexagonal.*.astar")):
    world = f.name[len("hexagonal."):-len(".astar")]
    tables = lab_tables(world)
    np.savez_compressed(fixtures / f"{world}.npz", **tables)
    if world in ORIGINAL:
        np.savez_compressed(out / f"{world}.npz", **tables)
print(f"{len(worlds)} worlds, spawn lists for {sorted(spawns)}; wrote {out} and {fixtures}")

# The 1000x1000 snapping lookups (nearest cell, and nearest free cell of 21_05) take seconds to compute, so the
# ones every default run needs ship precomputed; tests/test_world.py checks them against a fresh computation.
sys.path.insert(0, str(out.parents[1]))
import torch  # noqa: E402

from cellworld import geometry as geo  # noqa: E402
from cellworld.world import _lookup_table, grid_coordinates  # noqa: E402

centres = geo.cell_centres(grid_coordinates())
occ = torch.zeros(n, dtype=torch.bool)
occ[torch.tensor(worlds["21_05"])] = True
np.savez_compressed(out / "lookup.npz", snap_any=_lookup_table(centres, torch.arange(n)).numpy().astype(np.int16),
                    snap_free_21_05=_lookup_table(centres, torch.nonzero(~occ).squeeze(-1)).numpy().astype(np.int16))
