"""The one table of the behaviour metrics: key → label, unit, report format, definition, the paper's values and the
roles a metric plays. The study (:mod:`analysis.study`: its tables, ``summary.json`` and the README.md and
report.html it writes) and the report (:mod:`analysis.report`: report.html, metrics.csv) read their labels, units,
paper values and claims here, so a label is written once and every output shows the same one.

A label says what the metric measures (its code: :func:`analysis.metrics.population_metrics`; definitions:
docs/ANALYSIS.md §3), not what the paper calls it: "waiting (within 0.1 of the start for steps 1–6)", not "waiting at
the entrance". A paper value stands under the metric of its definition only (the paper's episode length is of
successful episodes: ``episode_length_success``).
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

__all__ = ["CLAIM_CONTRAST", "Claim", "METRIC_TABLE", "Metric", "PAPER_COLUMNS", "ROLES", "UNITS", "claims",
           "label", "paper_values", "with_role"]

#: the unit of a metric's values (what the study's formatting and its interval bounds read)
UNITS = ("share", "count", "steps", "arena units", "bits")
#: the report's cell formats: a share in %, an integer, 1–3 decimals, a list of (x, y) positions
FORMATS = ("pct", "int", "f1", "f2", "f3", "xy")
#: the paper's columns (Han et al., ICML 2025): its published mice, TD-MPC2 (the paper's "RL"), VP-TD-MPC2
PAPER_COLUMNS = ("mice", "tdmpc2", "vp_tdmpc2")
#: role → what a metric with it takes part in
ROLES = {
    "study": "a row of the study's metric tables (summary.json, README.md, report.html)",
    "report": "a row of analysis.report's metric table",
    "contrast": "tested in every contrast of a study (descriptive unless it is a claim's primary metric)",
    "power": "in the study's power table",
    "flag": "its controls are checked against the trained conditions (closeness to the mouse reference)",
    "competence": "the verdict on its claim needs a competent treatment (a stalling agent scores on it)",
    "ceiling": "untestable while the mice overlap each other below the paper's treatment value",
}
#: the contrast (treatment, baseline) that the paper's claims are about
CLAIM_CONTRAST = ("vp_tdmpc2", "tdmpc2")


@dataclass(frozen=True)
class Claim:
    """A paper claim about :data:`CLAIM_CONTRAST` whose one primary test is this metric (Holm across claims)."""

    name: str                      # e.g. "overlap up"
    order: int                     # its place in the paper's list of claims (the order of the claims' rows)
    sign: int                      # expected sign of treatment − baseline
    effect: float | None           # the paper's treatment − baseline (None: not stated)
    text: str                      # the paper's numbers in words


@dataclass(frozen=True)
class Metric:
    """One row: ``label`` (what it measures), ``unit`` (:data:`UNITS`), ``fmt`` (the report's cell format,
    :data:`FORMATS`), ``definition`` (one line, the code's), ``paper`` (column of :data:`PAPER_COLUMNS` → the
    paper's value under this definition; a pair is a range), ``claim`` and ``roles`` (:data:`ROLES`)."""

    label: str
    unit: str
    fmt: str
    definition: str
    paper: dict = field(default_factory=dict)
    claim: Claim | None = None
    roles: frozenset = frozenset()

    def __post_init__(self):
        if self.unit and self.unit not in UNITS:
            raise ValueError(f"unit {self.unit!r} is not one of {UNITS}")
        if self.fmt not in FORMATS:
            raise ValueError(f"format {self.fmt!r} is not one of {FORMATS}")
        if set(self.paper) - set(PAPER_COLUMNS) or set(self.roles) - set(ROLES):
            raise ValueError(f"{self.label}: paper columns {sorted(self.paper)} / roles {sorted(self.roles)} unknown")


def _m(label, unit, fmt, definition, roles=(), paper=None, claim=None) -> Metric:
    return Metric(label, unit, fmt, definition, dict(paper or {}), claim, frozenset(roles))


S, R = "study", "report"
#: key → :class:`Metric`, in display order (each consumer shows the rows of its role in this order)
METRIC_TABLE: OrderedDict[str, Metric] = OrderedDict([
    ("n_episodes", _m("episodes (N)", "count", "int", "evaluation episodes of the condition", [R])),
    ("n_units", _m("units (seeds / mice)", "count", "int", "statistical units: seeds for agents, mice for data", [R])),
    ("success", _m("success (goal without a puff; the paper's), raw", "share", "pct",
                   "episodes reaching the goal with no puff, unweighted over the episodes",
                   [S, R, "contrast", "power", "flag"], {"mice": 0.86, "tdmpc2": 0.80})),
    ("success_stratified", _m("success, post-stratified to the arena's spawn distribution", "share", "pct",
                              "success on on-line and off-line predator spawns, reweighted to the arena's shares",
                              [S, "contrast"])),
    ("goal_rate", _m("goal rate (puffs allowed)", "share", "pct", "episodes reaching the goal, puffed or not",
                     [S, R, "contrast"])),
    ("puffs", _m("puffs per episode", "count", "f2", "puffs on the analysed steps of an episode",
                 [S, R, "contrast"], claim=Claim("fewer puffs", 4, -1, None, "fewer puffs"))),
    ("episode_length", _m("episode length, goal-reaching (puffed or not), 5–50 steps", "steps", "f2",
                          "steps to the first goal state of goal-reaching episodes of 5 to 50 steps",
                          [S, R, "contrast", "flag"])),
    ("n_length", _m("goal-reaching episodes in the 5–50 filter", "count", "f1",
                    "goal-reaching episodes of 5 to 50 steps", [S, R])),
    ("episode_length_success", _m("episode length, successful (no puff), 5–50 steps (the paper's words)", "steps",
                                  "f2", "steps to the first goal state of successful episodes of 5 to 50 steps",
                                  [S, R, "contrast", "power", "flag", "competence"],
                                  {"mice": 14.04, "tdmpc2": 7.09, "vp_tdmpc2": (13.89, 14.25)},
                                  Claim("longer episodes", 3, +1, 13.89 - 7.09, "7.09 → 13.89 steps"))),
    ("n_length_success", _m("successful episodes in the 5–50 filter", "count", "f1",
                            "successful episodes of 5 to 50 steps", [S, R])),
    ("episode_length_all", _m("episode length, goal-reaching, unfiltered", "steps", "f2",
                              "steps to the first goal state of every goal-reaching episode",
                              [S, R, "contrast", "flag"])),
    ("episode_length_failures_300", _m("episode length, failures = 300", "steps", "f1",
                                       "steps to the goal, an episode that misses it counted as 300", [R])),
    ("space_explored", _m("space explored per episode, averaged (what the paper's text describes)", "share", "pct",
                          "share of the 295 free cells an episode's path passes through, averaged over episodes",
                          [S, R, "contrast", "flag"], {"mice": 0.77, "tdmpc2": 0.213})),
    ("space_explored_pooled_all", _m("space explored, pooled over all of a seed's evaluation episodes", "share",
                                     "pct", "share of the free cells the union of all the episodes' paths covers",
                                     [S], {"tdmpc2": 0.213})),
    ("space_explored_pooled", _m("space explored, pooled over matched N episodes", "share", "pct",
                                 "share of the free cells the paths of N episodes cover (mean over 200 subsets)",
                                 [S, R, "flag"])),
    ("space_explored_pooled_30", _m("space explored, pooled over a seed's 30 episodes (earlier reports)", "share",
                                    "pct", "share of the free cells 30 episodes' states visit (the earlier yardstick)",
                                    [S])),
    ("overlap_jaccard", _m("coverage overlap: Jaccard of visited cells (primary)", "share", "pct",
                           "|A ∩ M| / |A ∪ M| of the cells visited by N agent and N mouse episodes",
                           [S, R, "contrast", "power", "flag", "competence", "ceiling"],
                           {"tdmpc2": 0.209, "vp_tdmpc2": 0.861},
                           Claim("overlap up", 1, +1, 0.861 - 0.209, "20.9 % → 86.1 %"))),
    ("overlap_mice_cells", _m("share of the mice's cells the agent visits", "share", "pct",
                              "|A ∩ M| / |M| (a random walker maximises it)", [S, R, "flag"])),
    ("overlap_agent_cells", _m("share of the agent's cells the mice visit", "share", "pct",
                               "|A ∩ M| / |A| (staying in the start cell scores 100 %)", [S, R, "flag"])),
    ("occupancy_intersection", _m("time-weighted occupancy intersection Σ min (secondary)", "share", "pct",
                                  "Σ_c min(p_c, q_c) of the pooled time-weighted occupancies; not the paper's overlap",
                                  [S, R, "contrast", "flag"])),
    ("js_divergence", _m("Jensen–Shannon divergence of occupancies", "bits", "f3",
                         "½KL(p‖m) + ½KL(q‖m), m = (p + q)/2, base 2, of the same occupancies", [R])),
    ("wall_following", _m("wall-following trajectories (> 70 % of states within 0.1 of the wall)", "share", "pct",
                          "trajectories with more than 70 % of their states within 0.1 of the outer wall",
                          [S, R, "contrast", "flag"], {"mice": 0.70, "tdmpc2": 0.0})),
    ("wall_fraction", _m("share of states within 0.1 of the wall", "share", "pct",
                         "states within 0.1 of the outer wall, per trajectory, averaged", [R])),
    ("occlusion_mean_distance", _m("mean distance to the nearest obstacle", "arena units", "f3",
                                   "distance of the states to the nearest occluded cell, averaged", [R])),
    ("waiting", _m("waiting (within 0.1 of the start for steps 1–6)", "share", "pct",
                   "episodes whose prey stays within 0.1 of its start for steps 1–6 (shorter episodes do not wait)",
                   [S, R, "contrast", "power", "flag", "competence"],
                   {"mice": 0.277, "tdmpc2": 0.0, "vp_tdmpc2": 0.324},
                   Claim("waiting up", 2, +1, 0.324, "0 % → 32.4 %"))),
    ("slow_steps", _m("steps with displacement < 0.1 among steps 1–6", "steps", "f2",
                      "steps 1–6 whose displacement is below 0.1", [R])),
    ("leave_latency", _m("latency to leave the 0.1 disc around the start", "steps", "f2",
                         "first step at 0.1 or more from the start", [R])),
    ("detected", _m("episodes with a predator detection", "share", "pct",
                    "episodes in which the predator becomes visible", [S, R])),
    ("delta_before", _m("Δ goal distance 1 s before detection", "arena units", "f3",
                        "d_goal(t_d) − d_goal(t_d − 4)", [R])),
    ("delta_after", _m("Δ goal distance 1 s after detection", "arena units", "f3",
                       "d_goal(t_d + 4) − d_goal(t_d) (> 0: away from the goal)", [S, R])),
    ("retreat", _m("P(retreat after detection: Δ after > 0)", "share", "pct",
                   "detected episodes whose goal distance grows in the second after detection", [S, R])),
    ("first_steps_mean", _m("mean position of steps 1, 2, 3 (x, y)", "arena units", "xy",
                            "prey positions of steps 1–3, averaged per step", [R])),
])


def with_role(role: str) -> list[str]:
    """The keys of the metrics with ``role`` (:data:`ROLES`), in table order."""
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}; roles: {', '.join(ROLES)}")
    return [k for k, m in METRIC_TABLE.items() if role in m.roles]


def label(key: str, fallback: str | None = None) -> str:
    """The label of ``key``; ``fallback`` (e.g. a label stored in an old summary.json) for a key the table lacks."""
    if key in METRIC_TABLE:
        return METRIC_TABLE[key].label
    if fallback is None:
        raise KeyError(f"metric {key!r} is not in analysis.metric_table.METRIC_TABLE")
    return fallback


def paper_values(column: str) -> dict:
    """metric → the paper's value in ``column`` (:data:`PAPER_COLUMNS`), for the metrics that have one."""
    return {k: m.paper[column] for k, m in METRIC_TABLE.items() if column in m.paper}


def claims() -> OrderedDict:
    """claim name → its primary metric, in the paper's order of the claims."""
    with_claim = sorted((m.claim.order, m.claim.name, k) for k, m in METRIC_TABLE.items() if m.claim is not None)
    return OrderedDict((name, k) for _, name, k in with_claim)
