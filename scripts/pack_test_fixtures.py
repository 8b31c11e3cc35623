"""Pack the parts of the original cellworld_data files that tests/test_world.py compares against into compact
fixtures, so that those tests need nothing outside the repository.

Run once by maintainers, on a copy of germanespinosa/cellworld_data laid out as a CELLWORLD_CACHE tree:

    python scripts/pack_test_fixtures.py PATH/TO/CELLWORLD_DATA

Writes
* ``tests/data/lab_world.json``: the hexagonal world configuration (cell coordinates, connection pattern), the
  canonical implementation (cell locations, cell size), the occlusions of the worlds the tests load, the shipped
  spawn lists, and the names of all worlds with an occlusion list;
* ``tests/data/lab_21_05_steps.npz``: the A* step counts of 21_05 (``steps[src, dst]``, int8; -1 where the lab has none).

(The lab's next-hop tables and visibility graphs are the fixtures of ``tests/data/lab_tables/``, written by
``scripts/pack_world_data.py``.)
"""
import json
import pathlib
import sys

import numpy as np

if len(sys.argv) != 2:
    sys.exit(__doc__)
src = pathlib.Path(sys.argv[1])
out = pathlib.Path(__file__).resolve().parents[1] / "tests" / "data"
out.mkdir(parents=True, exist_ok=True)
#: the worlds whose occlusions tests/test_world.py checks
WORLDS = ("21_05", "00_00", "10_05", "clump01_05")


def read(*parts):
    return json.loads(src.joinpath(*parts).read_text())


config = read("world_configuration", "hexagonal")
implementation = read("world_implementation", "hexagonal.canonical")
names = sorted(f.name[len("hexagonal."):-len(".occlusions")] for f in (src / "cell_group").glob("hexagonal.*.occlusions"))
spawns = {f.name[len("hexagonal."):-len(".spawn_locations")]: json.loads(f.read_text())
          for f in sorted((src / "cell_group").glob("hexagonal.*.spawn_locations"))}
fixture = {
    "cell_coordinates": [[c["x"], c["y"]] for c in config["cell_coordinates"]],
    "connection_pattern": [[c["x"], c["y"]] for c in config["connection_pattern"]],
    "cell_locations": [[c["x"], c["y"]] for c in implementation["cell_locations"]],
    "cell_size": implementation["cell_transformation"]["size"],
    "occlusions": {w: read("cell_group", f"hexagonal.{w}.occlusions") for w in WORLDS},
    "spawn_locations": spawns,
    "worlds": names,
}
(out / "lab_world.json").write_text(json.dumps(fixture, separators=(",", ":")) + "\n")
steps = np.array(read("paths", "hexagonal.21_05.astar")["steps"], dtype=np.int8).reshape(331, 331)
np.savez_compressed(out / "lab_21_05_steps.npz", steps=steps)
print(f"wrote {out / 'lab_world.json'} ({len(names)} worlds) and {out / 'lab_21_05_steps.npz'}")
