"""The computed tables against the lab's published ones: every (src, dst) pair of the next-hop table and every cell
pair of the visibility graph, for the 7 worlds whose published tables ship as fixtures
(tests/data/lab_tables/<world>.npz: int16 next hops, visibility bit-packed along dst; written by
scripts/pack_world_data.py). Where a rule does not reproduce a world, the number of differing pairs is pinned."""
import pathlib

import numpy as np
import pytest
import torch

from cellworld import geometry as geo
from cellworld import lab_tables
from cellworld.world import (CONNECTION_PATTERN, TABLE_SOURCES, World, grid_coordinates, lab_cell_locations,
                             list_worlds, tables_source)

torch.set_num_threads(1)

FIXTURES = pathlib.Path(__file__).resolve().parent / "data" / "lab_tables"
#: pairs (of 331²) on which each next-hop rule differs from the published table; all are pairs of distinct free cells
DIFFERING = {  # world: (lab_current_rule, coordinates_rule)
    "00_00": (32712, 0), "00_09": (4742, 0), "05_05": (18417, 0), "10_05": (17949, 0), "15_05": (18687, 0),
    "21_05": (0, 17764), "clump01_05": (1362, 16666)}
#: the same as a share of the pairs of distinct free cells, in % (as docs/ENVIRONMENT.md states them)
AGREE_PCT = {"00_00": (70.05, 100), "00_09": (90.33, 100), "05_05": (78.77, 100), "10_05": (79.30, 100),
             "15_05": (78.45, 100), "21_05": (100, 79.52), "clump01_05": (98.42, 80.65)}
REFERENCE = sorted(DIFFERING)


def _lab(name):
    with np.load(FIXTURES / f"{name}.npz") as f:
        hop = torch.from_numpy(f["next_hop"].astype(np.int64))
        vis = torch.from_numpy(np.unpackbits(f["visibility"], axis=1, count=331).astype(bool))
    return hop, vis


def test_fixtures_present():
    assert sorted(p.stem for p in FIXTURES.glob("*.npz")) == REFERENCE


@pytest.mark.parametrize("name", REFERENCE)
def test_world_tables_equal_the_lab_tables(name):
    """Shipped worlds use the published tables; the numbered ones compute coordinates_rule, exact on these five."""
    w = World.load(name)
    hop, vis = _lab(name)
    assert torch.equal(w.next_hop, hop)
    assert torch.equal(w.visibility, vis)
    assert w.tables_source == ("original" if name in ("21_05", "clump01_05") else "computed_coordinates_rule")
    assert w.tables_provenance["source"] == w.tables_source


@pytest.mark.parametrize("name", REFERENCE)
def test_lab_visibility_rule_is_exact(name):
    w = World.load(name)
    assert torch.equal(lab_tables.cell_visibility(lab_cell_locations(), w.occluded), _lab(name)[1])


@pytest.mark.parametrize("name", REFERENCE)
def test_next_hop_rules_against_the_published_tables(name):
    """lab_current_rule reproduces 21_05 only, coordinates_rule the five numbered worlds 00_00 … 15_05; the
    differing pairs are counted exactly (and are pairs of distinct free cells, where the rules have a choice)."""
    w, hop = World.load(name), _lab(name)[0]
    free = ~w.occluded
    choice = free.unsqueeze(0) & free.unsqueeze(1) & ~torch.eye(331, dtype=torch.bool)
    for rule, differing, pct in zip(lab_tables.RULES, DIFFERING[name], AGREE_PCT[name]):
        got = lab_tables.next_hop_table(w.coords, lab_cell_locations(), w.occluded, CONNECTION_PATTERN, rule)
        assert int((got != hop).sum()) == int((got != hop)[choice].sum()) == differing, rule
        assert 100 * (got == hop)[choice].double().mean().item() == pytest.approx(pct, abs=0.005), rule


def test_rule_names():
    assert lab_tables.RULES == ("lab_current_rule", "coordinates_rule")
    w = World.load("00_09")
    args = (w.coords, lab_cell_locations(), w.occluded, CONNECTION_PATTERN)
    for old, new in lab_tables.RULE_ALIASES.items():  # the names of earlier versions still work
        assert torch.equal(lab_tables.next_hop_table(*args, old), lab_tables.next_hop_table(*args, new))
    with pytest.raises(ValueError, match="unknown next-hop rule 'lab_rule'; one of"):
        lab_tables.next_hop_table(*args, "lab_rule")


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
    counts = {s: sum(v == s for v in sources.values()) for s in TABLE_SOURCES}
    assert counts == {"original": 2, "imported": 0, "computed_coordinates_rule": 723, "computed_lab_current_rule": 65}
    assert sources["21_05"] == sources["clump01_05"] == "original"
    assert sources["18_10"] == "computed_coordinates_rule" and sources["oasis_14_02"] == "computed_lab_current_rule"


def test_old_source_labels_raise():
    source = tables_source("18_10")
    for old, new in (("lab_rule", "computed_coordinates_rule"), ("approximated", "computed_lab_current_rule")):
        with pytest.raises(ValueError, match=f"'{old}' was renamed '{new}'"):
            source == old  # noqa: B015
        with pytest.raises(ValueError, match="was renamed"):
            old != source  # noqa: B015
    assert source == "computed_coordinates_rule" and source != "original" and isinstance(source, str)
    assert {source: 1}["computed_coordinates_rule"] == 1


def test_open_world_sees_everything():
    vis = lab_tables.cell_visibility(lab_cell_locations(), torch.zeros(331, dtype=torch.bool))
    assert bool(vis.all())
