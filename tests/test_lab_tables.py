"""The lab's tables reproduced exactly: every (src, dst) pair of the next-hop table and every cell pair of the
visibility graph, for the 7 worlds whose lab tables ship as fixtures (tests/data/lab_tables/<world>.npz:
int16 next hops, visibility bit-packed along dst; written by scripts/pack_world_data.py)."""
import pathlib

import numpy as np
import pytest
import torch

from cellworld import geometry as geo
from cellworld import lab_tables
from cellworld.world import CONNECTION_PATTERN, World, grid_coordinates, lab_cell_locations, list_worlds, tables_source

torch.set_num_threads(1)

FIXTURES = pathlib.Path(__file__).resolve().parent / "data" / "lab_tables"
#: the rule that reproduces each reference world's next hops (clump01_05: none, its original tables ship)
RULE = {"00_00": "coordinates", "00_09": "coordinates", "05_05": "coordinates", "10_05": "coordinates",
        "15_05": "coordinates", "21_05": "locations"}
REFERENCE = sorted(RULE) + ["clump01_05"]


def _lab(name):
    with np.load(FIXTURES / f"{name}.npz") as f:
        hop = torch.from_numpy(f["next_hop"].astype(np.int64))
        vis = torch.from_numpy(np.unpackbits(f["visibility"], axis=1, count=331).astype(bool))
    return hop, vis


def test_fixtures_present():
    assert sorted(p.stem for p in FIXTURES.glob("*.npz")) == REFERENCE


@pytest.mark.parametrize("name", REFERENCE)
def test_world_tables_equal_the_lab_tables(name):
    w = World.load(name)
    hop, vis = _lab(name)
    assert torch.equal(w.next_hop, hop)
    assert torch.equal(w.visibility, vis)
    assert w.tables_source == ("original" if name in ("21_05", "clump01_05") else "lab_rule")


@pytest.mark.parametrize("name", REFERENCE)
def test_lab_visibility_rule_is_exact(name):
    w = World.load(name)
    assert torch.equal(lab_tables.cell_visibility(lab_cell_locations(), w.occluded), _lab(name)[1])


@pytest.mark.parametrize("name", sorted(RULE))
def test_lab_next_hop_rule_is_exact(name):
    w = World.load(name)
    got = lab_tables.next_hop_table(w.coords, lab_cell_locations(), w.occluded, CONNECTION_PATTERN, RULE[name])
    assert torch.equal(got, _lab(name)[0])


def test_no_rule_reproduces_clump01_05():
    w, hop = World.load("clump01_05"), _lab("clump01_05")[0]
    for rule in lab_tables.SCAN_ORDER:
        got = lab_tables.next_hop_table(w.coords, lab_cell_locations(), w.occluded, CONNECTION_PATTERN, rule)
        assert not torch.equal(got, hop)


def test_visibility_is_looser_than_exact_line_of_sight_only_where_segments_touch():
    """Every pair the lab rule and exact LOS disagree on is visible to the lab and touches an occluder."""
    w = World.load("10_05")
    c = w.centres
    exact = geo.line_of_sight(c.unsqueeze(1), c.unsqueeze(0), w.occluder_centres)
    free = ~w.occluded
    exact &= free.unsqueeze(0) & free.unsqueeze(1)
    differ = w.visibility != exact
    assert bool((w.visibility[differ]).all()) and 0 < int(differ.sum()) < 0.01 * 331 * 331
    a, b = differ.nonzero(as_tuple=True)
    gap = geo.point_segment_distance(w.occluder_centres.unsqueeze(0), c[a].unsqueeze(1), c[b].unsqueeze(1))
    # a segment touching a hexagon passes between its apothem and its circumradius from the centre
    assert bool((gap.min(1).values <= geo.CELL_RADIUS + 1e-9).all())


def test_lab_locations_are_the_cell_centres():
    assert (lab_cell_locations() - geo.cell_centres(grid_coordinates())).abs().max() < 1e-15


def test_tables_source_of_every_world():
    sources = {name: tables_source(name) for name in list_worlds()}
    counts = {s: sum(v == s for v in sources.values()) for s in ("original", "lab_rule", "approximated")}
    assert counts == {"original": 2, "lab_rule": 723, "approximated": 65}
    assert sources["21_05"] == sources["clump01_05"] == "original"
    assert sources["18_10"] == "lab_rule" and sources["oasis_14_02"] == "approximated"


def test_open_world_sees_everything():
    vis = lab_tables.cell_visibility(lab_cell_locations(), torch.zeros(331, dtype=torch.bool))
    assert bool(vis.all())
