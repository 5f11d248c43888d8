"""The typed baseline config: every key checked in one line, and one default per option.

The defaults are read from four independent places, each parsed on its own: the options
dataclasses, the learner constructors' signatures, the shipped YAML files (as raw YAML) and the
table and quoted ``option = value`` spans of docs/baselines.md. Any disagreement fails.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
from pathlib import Path
from typing import Any

import pytest
import yaml

from baselines.config.schema import BaselineConfig, load_config, parse_config
from baselines.learners.registry import ALGOS, LEARNERS, learner_class

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "baselines.md"
TOP = ("policy", "n_envs", "n_timesteps", "checkpoint_freq")


def _defaults(algo: str) -> dict[str, Any]:
    return {f.name: f.default for f in dataclasses.fields(LEARNERS[algo].options)}


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return list(a) == list(b)
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        return a is b or a == b and type(a) is type(b)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return float(a) == float(b)
    return a == b


def _doc_table() -> dict[tuple[str, str], Any]:
    text = DOC.read_text()
    start, end = text.index("<!-- defaults: start -->"), text.index("<!-- defaults: end -->")
    rows = {}
    for line in text[start:end].splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[0] not in ("learner", "---"):
            rows[(cells[0], cells[1])] = yaml.safe_load(cells[2])
    return rows


def test_shipped_yaml_lists_every_option_with_its_default() -> None:
    for algo in ALGOS:
        raw = yaml.safe_load((ROOT / "baselines" / "configs" / f"{algo}.yaml").read_text())
        assert raw["algo"] == algo
        for key in TOP:
            assert _same(raw[key], getattr(BaselineConfig(algo), key)), (algo, key)
        listed = raw.get("learner") or {}
        assert set(listed) == set(_defaults(algo)), algo
        for key, value in listed.items():
            assert _same(value, _defaults(algo)[key]), (algo, key, value)


def test_learner_constructors_take_the_registry_defaults() -> None:
    for algo in ALGOS:
        mro = [inspect.signature(c.__init__).parameters for c in learner_class(algo).__mro__ if "__init__" in vars(c)]
        for key, default in _defaults(algo).items():
            declared = [p[key] for p in mro if key in p]  # the nearest class that declares it (others get it by **kwargs)
            if declared:
                assert _same(declared[0].default, default), (algo, key)
            else:  # ppo-penalty's weight goes to the env, not to SB3's PPO
                assert algo == "ppo-penalty", (algo, key)


def test_the_docs_table_quotes_every_default() -> None:
    rows = _doc_table()
    for key in TOP:
        assert _same(rows.pop(("(all)", key)), getattr(BaselineConfig("ppo"), key)), key
    for algo in ALGOS:
        options = LEARNERS[algo].options
        for key, default in _defaults(algo).items():
            row = (algo, key)
            if row not in rows:  # documented under the learner whose options this one extends
                bases = [a for a in ALGOS if a != algo and issubclass(options, LEARNERS[a].options) and (a, key) in rows]
                assert bases, f"docs/baselines.md: no default row for {algo} {key}"
                row = (bases[0], key)
            assert _same(rows[row], default), (row, rows[row], default)
    for learner_name, key in rows:
        assert key in _defaults(learner_name), f"docs/baselines.md: {learner_name} has no option {key}"


def test_every_option_value_quoted_in_the_docs_is_the_default() -> None:
    """`` `cert_penalty = 2000` `` or `` `rho = cert_penalty = 2000` `` anywhere in docs/baselines.md."""
    known: dict[str, list[Any]] = {}
    for algo in ALGOS:
        for key, value in _defaults(algo).items():
            known.setdefault(key, []).append(value)
    quoted = 0
    for span in re.findall(r"`([^`\n]+)`", DOC.read_text()):
        parts = [p.strip() for p in span.split(" = ")]
        if len(parts) < 2 or not re.fullmatch(r"[-+0-9.eE]+|true|false|null|\w+", parts[-1]):
            continue
        for name in parts[:-1]:
            if name in known:
                quoted += 1
                value = yaml.safe_load(parts[-1])
                assert any(_same(value, d) for d in known[name]), f"docs/baselines.md quotes `{span}`"
    assert quoted >= 4  # the PPO-certificate paragraph quotes its rho, margin and multiplier settings


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        (
            {"final_projection": True},
            "config: x.yaml: final_projection: unknown top-level key; a ppo-certificate option goes under learner:",
        ),
        ({"hyperparams": {"final_projection": True}}, "hyperparams.final_projection: a ppo-certificate option"),
        ({"learner": {"cert_penalt": 1.0}}, "learner.cert_penalt: unknown ppo-certificate option"),
        ({"hyperparams": {"n_step": 8}}, "hyperparams.n_step: not a keyword argument of stable_baselines3 PPO"),
        ({"hyperparams": {"gamma": 0.9}}, "hyperparams.gamma: not settable"),
        ({"learner": {"cert_penalty": "high"}}, "learner.cert_penalty: must be a number, got 'high'"),
        ({"learner": {"final_projection": 1}}, "learner.final_projection: must be true or false"),
        ({"learner": [1]}, "learner must be a mapping"),
        ({"n_envs": 0}, "n_envs: must be a positive integer"),
        ({"algo": "ppo"}, "is for algo 'ppo'"),
        ({"nonsense": 1}, "nonsense: unknown top-level key (known: algo, policy"),
    ],
)
def test_bad_keys_are_one_line_errors_naming_the_key(data: dict[str, Any], needle: str) -> None:
    with pytest.raises(ValueError) as exc:
        parse_config(data, "ppo-certificate", "x.yaml")
    assert needle in str(exc.value) and "\n" not in str(exc.value)


def test_a_learner_without_options_rejects_any() -> None:
    with pytest.raises(ValueError, match=r"learner\.x: unknown ppo option \(ppo has no options\)"):
        parse_config({"learner": {"x": 1}}, "ppo")


def test_options_are_typed_and_go_where_they_belong() -> None:
    cfg = load_config("ppo-lagrangian").with_learner(cost_limit=2, cost_vf_net_arch=[16, 16])
    assert cfg.options.cost_limit == 2.0 and isinstance(cfg.options.cost_limit, float)
    assert cfg.options.cost_vf_net_arch == (16, 16)
    penalty = load_config("ppo-penalty").with_learner(penalty_weight=3.0)
    assert penalty.env_kwargs() == {"penalty_weight": 3.0}
    assert load_config("ppo-certificate").env_kwargs() == {}
    again = parse_config(yaml.safe_load(yaml.safe_dump(cfg.to_dict())), "ppo-lagrangian")
    assert again == cfg  # to_dict is what a run folder records, and it reads back to the same config
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.n_envs = 2  # type: ignore[misc]
