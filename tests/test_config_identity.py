"""The configs that studies train with do not drift: a refactoring of ``conf/`` or of the schemas must leave the
resolved config of every study condition value-identical, and every stored run's config must still be what its
stored overrides compose to (a committed or in-flight run resumes and is evaluated with the config it trained with).

``tests/data/study_configs.json`` holds, per ``<study>/<condition>`` at the study's own preset (cpu where it names
none), the SHA-256 of its resolved config (first seed; the runtime keys left out). A change that is meant to alter
a study's runs rewrites it: ``python tests/test_config_identity.py --write`` (and says why in its commit)."""
from __future__ import annotations

import hashlib
import json
import pathlib
import sys

import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
SNAPSHOT = ROOT / "tests" / "data" / "study_configs.json"

#: stored runs whose config predates a change of the conf/ defaults (their stored config is the one that resumes;
#: these keys did not exist yet or had another value when they trained): run directory glob → those keys
DRIFTED = {
    "results/paper_regime/runs/*": {"checkpoint.every"},            # preset=regime: 10000 -> 5000 after they ran
    "results/paper_regime/pilot_model_cpu/runs/tdmpc2_seed*": {"checkpoint.every"},
    "results/paper_regime/pilot/runs/*": {"agent.compile", "checkpoint.every", "eval.validation_episodes",
                                          "eval.validation_seed", "model.latent_dim", "model.enc_dim", "model.mlp_dim",
                                          "model.num_bins"},
    "results/vp_vs_tdmpc2/runs/*": {"agent.compile", "eval.validation_episodes", "eval.validation_seed",
                                    "value.dedup"},
}


def _digest(cfg: dict) -> str:
    from analysis.stored import RUNTIME_KEYS

    body = {k: v for k, v in cfg.items() if k not in RUNTIME_KEYS}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _compose_all(pairs: list[tuple[str, list[str]]]) -> dict[str, dict]:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    import training  # noqa: F401  (the schemas)

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return {name: OmegaConf.to_container(compose(config_name="train", overrides=list(o)), resolve=True,
                                             enum_to_str=True) for name, o in pairs}


def study_conditions() -> list[tuple[str, list[str]]]:
    """(``<study>/<condition>``, its full overrides with its first seed) of every ``conf/study/*.yaml``."""
    from study import reproduce as R

    out = []
    for path in sorted(R.STUDIES.glob("*.yaml")):
        study = R.load_study(path.stem)
        seeds = R.condition_seeds(study)
        for name, ovr in R.condition_overrides(study, study.get("preset") or "cpu", []).items():
            out.append((f"{study['name']}/{name}", [*ovr, f"seed={seeds[name][0]}"]))
    return out


def stored_runs() -> list[pathlib.Path]:
    """The committed training run directories (finished and in flight) that hold a stored config."""
    return sorted(p.parent.parent for p in ROOT.glob("results/**/.hydra/config.yaml")
                  if "agent" in (yaml.safe_load(p.read_text()) or {}))


def test_every_study_condition_composes_as_recorded():
    recorded = json.loads(SNAPSHOT.read_text())
    now = {k: _digest(v) for k, v in _compose_all(study_conditions()).items()}
    assert set(now) == set(recorded), "studies or conditions changed: rewrite the snapshot (module docstring)"
    changed = sorted(k for k in now if now[k] != recorded[k])
    assert not changed, f"the resolved config of these study conditions changed: {changed}"


def test_stored_runs_recompose_to_their_stored_config():
    """A committed run (``results/*/runs/*``, the pilots) and a packed in-flight run (``results/*/inflight/*``):
    its stored overrides compose to its stored config, every leaf the same but the keys :data:`DRIFTED` lists."""
    from training.run_dir import config_diff, stored_config, stored_overrides

    runs = stored_runs()
    assert any("runs" in r.parts for r in runs)   # in-flight states come and go: checked whenever one is committed
    composed = _compose_all([(str(r), stored_overrides(r)) for r in runs])
    bad = []
    for r in runs:
        rel = r.relative_to(ROOT)
        allowed = set().union(*(keys for pat, keys in DRIFTED.items() if rel.match(pat)))
        diff = {k: v for k, v in config_diff(stored_config(r), composed[str(r)]).items() if k not in allowed}
        if diff:
            bad.append(f"{rel}: {diff}")
    assert not bad, "\n".join(bad)


def test_a_presets_vp_settings_are_written_once_in_its_yaml():
    """The VP grid of preset=regime|cpu (and preset=paper's sampled actions) is in conf/preset/value/: a run of the
    preset gets it with or without study.reproduce, which names it in its runs' overrides (their run
    directories' names)."""
    from study import reproduce as R

    assert R.PRESETS["regime"]["vp"] == R.PRESETS["cpu"]["vp"] == ["value.grid_size=4"]
    assert R.PRESETS["paper"]["vp"] == ["value.actions=sample"] and R.PRESETS["paper_release"]["vp"] == []
    cfgs = _compose_all([("vp", ["preset=regime", "experiment=vp_tdmpc2"]), ("plain", ["experiment=vp"]),
                         ("tisb", ["preset=regime", "experiment=tisb"]), ("paper", ["preset=paper", "experiment=vp"])])
    assert cfgs["vp"]["value"]["grid_size"] == 4 and cfgs["plain"]["value"]["grid_size"] == 20
    assert cfgs["paper"]["value"]["actions"] == "sample" and cfgs["plain"]["value"]["actions"] == "grid"
    assert not cfgs["tisb"]["value"]                   # value=td: the loss's own target, an empty node


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    sys.path.insert(0, str(ROOT))
    digests = {k: _digest(v) for k, v in _compose_all(study_conditions()).items()}
    SNAPSHOT.write_text(json.dumps(digests, indent=1, sort_keys=True) + "\n")
    print(f"{SNAPSHOT}: {len(digests)} study conditions")
