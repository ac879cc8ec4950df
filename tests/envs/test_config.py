"""Every field of every config dataclass is type- and range-checked at build, in one line naming its key.

The bad inputs are generated from the configs themselves (annotations and `@checked` range tables),
so a field added later is walked too, and a numeric field added without a range fails
`test_every_field_has_a_range`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from typing import Any

import pytest

from hexwarp.config_check import Choices, Interval, config_key, field_ranges, field_types
from hexwarp.envs.config import EnvCfg, SimCfg, parse_override_pairs, to_dict, with_overrides
from hexwarp.tasks import TASKS, TrainCfg, resolve_task
from hexwarp.terrain import TerrainCfg

# Base configs the bad values are put into: the env tree with a terrain (so TerrainCfg is reached
# through `terrain.*` overrides, as on the command line) and the PPO config.
ROOTS: tuple[Any, ...] = (EnvCfg(num_envs=2, terrain=TerrainCfg(), curriculum=True), TrainCfg())

# Strings without a fixed set of values: a path, a run name, and reward-term names (checked against
# the reward registry by RewardCfg itself; see test_unknown_reward_term_names_the_key).
FREE_STRINGS = {"robot.urdf", "train.experiment_name", "train.wandb_project", "rewards.terms[][0]", "rewards.joint_sets[][0]"}


def _optional_of(tp: Any) -> Any:
    args = typing.get_args(tp)
    return args[0] if type(None) in args and len(args) == 2 else None


def _walk(cls: type, seen: dict[type, None]) -> dict[type, None]:
    """Every config class reachable from `cls` (itself first), through nested and optional fields."""
    seen[cls] = None
    for tp in field_types(cls).values():
        tp = _optional_of(tp) or tp
        if dataclasses.is_dataclass(tp) and tp not in seen:
            _walk(tp, seen)
    return seen


CONFIG_CLASSES = list({c: None for root in ROOTS for c in _walk(type(root), {})})


def _key(cls: type, name: str) -> str:
    return f"{config_key(cls)}.{name}" if config_key(cls) else name


def _leaves() -> list[tuple[Any, type, str, Any, Any]]:
    """(root, class, field name, annotation, range spec) for every field of every config class."""
    out = []
    for root in ROOTS:
        for cls in _walk(type(root), {}):
            ranges = field_ranges(cls)
            for name, tp in field_types(cls).items():
                out.append((root, cls, name, tp, ranges.get(name)))
    return out


def _value_at(root: Any, key: str) -> Any:
    obj = root
    for part in _override_key(root, key).split("."):
        obj = getattr(obj, part)
    return obj


def _override_key(root: Any, key: str) -> str:
    """The dotted key relative to `root` (TrainCfg's fields are set as `name`, reported as `train.name`)."""
    prefix = config_key(type(root))
    return key[len(prefix) + 1:] if prefix else key


def _wrong_types(tp: Any, default: Any) -> list[Any]:
    """Values of the wrong type for annotation `tp` (JSON and Python mistakes alike)."""
    if _optional_of(tp) is not None:
        return [v for v in _wrong_types(_optional_of(tp), default) if v is not None]
    if tp is bool:
        return [1, 0.0, "true", None]
    if tp is int:
        return [True, 2.5, 3.0, "3", None]
    if tp is float:
        return [True, False, "abc", "0.5", None, [0.5]]
    if tp is str:
        return [1, True, None, ("cpg",)]
    if dataclasses.is_dataclass(tp):
        return [1, True, "x", {"a": 1}, None]
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        variadic = len(args) == 2 and args[1] is Ellipsis
        out: list[Any] = [1, "ab", None]
        if default is None:  # an optional tuple left unset: no arity or element cases to derive
            return out
        if not variadic:
            out += [tuple(default[:-1]), tuple(default) + (default[0],)]  # one too few, one too many
        out += [(bad,) + tuple(default[1:]) for bad in _wrong_types(args[0], default[0])[:2]]
        return out
    raise AssertionError(f"no wrong-type values for {tp!r}")


def _out_of_range(tp: Any, spec: Any, default: Any) -> list[Any]:
    """Values of the right type just outside `spec` (an Interval, Choices or per-position tuple)."""
    if _optional_of(tp) is not None and default is not None:  # an optional value that is set by default
        return _out_of_range(_optional_of(tp), spec, default)
    if tp is int or tp is float:
        assert isinstance(spec, Interval), f"no range for a number ({tp!r})"
        out: list[Any] = []
        if math.isfinite(spec.lo):
            out.append((spec.lo if spec.lo_open else spec.lo - 1) if tp is int else
                       (spec.lo if spec.lo_open else spec.lo - max(1e-6, 1e-6 * abs(spec.lo))))
        if math.isfinite(spec.hi):
            out.append((spec.hi if spec.hi_open else spec.hi + 1) if tp is int else
                       (spec.hi if spec.hi_open else spec.hi + max(1e-6, 1e-6 * abs(spec.hi))))
        if tp is float:
            out += [math.nan, math.inf, -math.inf]
        return [int(v) if tp is int else float(v) for v in out]
    if tp is str:
        return ["no_such_value"] if isinstance(spec, Choices) else []
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        variadic = len(args) == 2 and args[1] is Ellipsis
        out = []
        for i, elem in enumerate(default):
            elem_tp = args[0] if variadic else args[i]
            elem_spec = spec[i] if isinstance(spec, tuple) and not variadic else spec
            for bad in _out_of_range(elem_tp, elem_spec, elem):
                out.append(tuple(default[:i]) + (bad,) + tuple(default[i + 1:]))
        return out
    return []  # bools and nested configs have no range


def _cases() -> list[tuple[Any, str, Any, str]]:
    """(root, dotted key, bad value, what is wrong) for every field."""
    cases = []
    for root, cls, name, tp, spec in _leaves():
        key = _key(cls, name)
        default = _value_at(root, key)
        cases += [(root, key, v, "type") for v in _wrong_types(tp, default)]
        cases += [(root, key, v, "range") for v in _out_of_range(tp, spec, default)]
    return cases


CASES = _cases()


def _build(root: Any, key: str, value: Any) -> Any:
    return with_overrides(root, {_override_key(root, key): value})


@pytest.mark.parametrize(("root", "key", "value", "what"), CASES,
                         ids=[f"{k}={v!r}:{w}" for _, k, v, w in CASES])
def test_bad_value_is_a_one_line_error_naming_the_key(root: Any, key: str, value: Any, what: str) -> None:
    with pytest.raises(ValueError) as info:
        _build(root, key, value)
    message = str(info.value)
    assert message.startswith(key), message  # "sim.dt = ..." or, inside a tuple, "sim.contact.solimp[1] = ..."
    assert " must be " in message and "\n" not in message, message


def test_the_walk_reaches_every_config_class_and_tries_both_kinds_of_bad_value() -> None:
    from hexwarp.envs.config import (ActionCfg, CommandCfg, ContactCfg, CPGCfg, HeightScanCfg, ObsCfg, RandomizationCfg,
                                     RewardCfg, RobotCfg)

    expected = {EnvCfg, SimCfg, ContactCfg, RobotCfg, CPGCfg, ActionCfg, CommandCfg, RewardCfg, ObsCfg, TerrainCfg,
                TrainCfg, HeightScanCfg, RandomizationCfg}
    assert set(CONFIG_CLASSES) == expected
    keys = {_key(cls, name) for _, cls, name, _, _ in _leaves()}
    assert {k for _, k, _, w in CASES if w == "type"} == keys  # every field gets a wrong type
    ranged = {k for _, k, _, w in CASES if w == "range"}
    unranged = {_key(cls, name) for _, cls, name, tp, _ in _leaves()
                if tp is bool or dataclasses.is_dataclass(_optional_of(tp) or tp)}
    unranged |= {"robot.urdf", "train.experiment_name", "train.wandb_project"}  # free-form strings
    assert ranged == keys - unranged  # and every field with a range an out-of-range value
    assert len(CASES) > 500


def _assert_specs_complete(tp: Any, spec: Any, where: str) -> None:
    """Every number (also inside tuples) has an Interval, every string Choices or a FREE_STRINGS entry."""
    if tp is int or tp is float:
        assert isinstance(spec, Interval), f"{where}: a number without a range"
    elif tp is str:
        assert isinstance(spec, Choices) or where in FREE_STRINGS, f"{where}: a string without valid values"
    elif typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        variadic = len(args) == 2 and args[1] is Ellipsis
        for i, elem_tp in enumerate(args[:1] if variadic else args):
            elem_spec = spec[i] if isinstance(spec, tuple) and not variadic else spec
            _assert_specs_complete(elem_tp, elem_spec, f"{where}[]" if variadic else f"{where}[{i}]")


def test_every_field_has_a_range() -> None:
    for _, cls, name, tp, spec in _leaves():
        _assert_specs_complete(tp, spec, _key(cls, name))


def test_unknown_reward_term_names_the_key() -> None:
    env = EnvCfg()
    with pytest.raises(ValueError, match=r"^rewards.terms: unknown reward terms \['no_such_term'\]"):
        with_overrides(env, {"rewards.terms": (("no_such_term", 1.0),)})
    with pytest.raises(ValueError, match=r"^rewards.joint_sets: unknown reward terms \['hip_rotaton'\]"):
        with_overrides(env, {"rewards.joint_sets": (("hip_rotaton", "coxa"),)})


@pytest.mark.parametrize(("pair", "message"), [
    ("sim.dt=true", "sim.dt = True: must be a float in [1e-05, 0.01]"),
    ("sim.dt=0.5", "sim.dt = 0.5: must be a float in [1e-05, 0.01]"),
    ("sim.dt=abc", "sim.dt = 'abc': must be a float in [1e-05, 0.01]"),
    ("sim.dt=1e-300", "sim.dt = 1e-300: must be a float in [1e-05, 0.01]"),  # an overflow once in the env
    ("sim.gravity=[0, 0, -inf]", "sim.gravity = '[0, 0, -inf]': must be a tuple of 3 finite floats, each in "
                                 "[-100, 100] (JSON has no inf or nan: give finite numbers)"),
    ("sim.contact.solref=[0.01]", "sim.contact.solref = (0.01,): must be a tuple of 2 finite floats, [0] in (0, 1], "
                                  "[1] in (0, 10]"),
    ("terrain.horizontal_scale=1e-300", "terrain.horizontal_scale = 1e-300: the map of 10 x 20 blocks of (8.0, 8.0) m "
                                        "with 25.0 m borders would be about 10^604 vertices, over the 2,147,483,647 "
                                        "a heightfield holds (int32 indices): raise horizontal_scale or make the map "
                                        "smaller"),
    ("sim.substeps=2.5", "sim.substeps = 2.5: must be an int in [1, 100]"),
    ("sim.friction=-2", "sim.friction = -2: must be a float in [0, 10]"),
    ("sim.episode_length_s=1e9", "sim.episode_length_s = 1000000000.0: must be a float in (0, 3600]"),
    ("sim.contact.foot_link_shapes=shin", "sim.contact.foot_link_shapes = 'shin': must be one of ('all', 'foot')"),
    ("obs.clip=0", "obs.clip = 0: must be a float in (0, 1000000]"),
    ("env_spacing=-3", "env_spacing = -3: must be a float in (0, 100]"),
    ("num_envs=0", "num_envs = 0: must be an int in [1, 1000000]"),
    ("sim=1", "sim = 1: must be a SimCfg; override its fields one by one (sim.dt=VALUE)"),
    ("cpg.phases=[0, 1]", "cpg.phases = (0, 1): must be a tuple of 6 finite floats, each in [-6.28319, 6.28319]"),
])
def test_command_line_values_fail_at_build_with_the_exact_message(pair: str, message: str) -> None:
    with pytest.raises(ValueError) as info:
        resolve_task("hexapod_rough", env_overrides=parse_override_pairs([pair]))
    assert str(info.value) == message


def test_train_numbers_out_of_range_are_errors_not_defaults() -> None:
    for kwargs, message in [({"max_iterations": 0}, "train.max_iterations = 0: must be an int in [1, 1000000]"),
                            ({"max_iterations": -1}, "train.max_iterations = -1: must be an int in [1, 1000000]")]:
        with pytest.raises(ValueError) as info:
            resolve_task("hexapod_flat", **kwargs)
        assert str(info.value) == message
    with pytest.raises(ValueError, match=r"^train.save_interval = 0: must be an int in \[1, "):
        dataclasses.replace(TrainCfg(), save_interval=0)


def test_valid_values_are_normalised() -> None:
    """A JSON int is fine for a float field (stored as a float); lists become tuples (configs stay hashable)."""
    cfg = resolve_task("hexapod_flat", env_overrides=parse_override_pairs(
        ["sim.friction=1", "action.k1_range=[0, 0.1]", "cpg.phases=[0, 1, 0, 1, 0, 1]", "sim.substeps=10",
         "sim.dt=0.0005"])).env
    assert type(cfg.sim.friction) is float and cfg.sim.friction == 1.0
    assert cfg.action.k1_range == (0.0, 0.1) and all(type(x) is float for x in cfg.action.k1_range)
    assert cfg.cpg.phases == (0.0, 1.0, 0.0, 1.0, 0.0, 1.0) and type(cfg.sim.substeps) is int
    hash(cfg)


def test_range_ends_are_inclusive_or_exclusive_as_written() -> None:
    assert with_overrides(SimCfg(), {"dt": 0.0025}).dt == 0.0025  # the largest dt the default solref allows
    assert with_overrides(SimCfg(), {"dt": 1e-5}).dt == 1e-5  # the smallest (tests/envs/test_env.py runs it)
    assert with_overrides(SimCfg(), {"substeps": 100, "episode_length_s": 3600}).substeps == 100
    assert with_overrides(TrainCfg(), {"gamma": 1, "lam": 0}).gamma == 1.0
    for key, value in [("sim.dt", 0.0), ("sim.substeps", 101), ("terrain.slope_angle_max_deg", 90.0)]:
        with pytest.raises(ValueError, match=f"^{key} = "):
            _build(ROOTS[0], key, value)


def _from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Rebuild a config from its stored (JSON) form: nested dicts, lists for tuples."""
    kwargs = {}
    for name, tp in field_types(cls).items():
        inner = _optional_of(tp) or tp
        value = data[name]
        kwargs[name] = _from_dict(inner, value) if dataclasses.is_dataclass(inner) and value is not None else value
    return cls(**kwargs)


@pytest.mark.parametrize("name", sorted(TASKS))
def test_every_task_config_builds_and_survives_a_json_round_trip(name: str) -> None:
    task = TASKS[name]
    assert resolve_task(name, num_envs=2, seed=3).env.num_envs == 2
    for cfg in (task.env, task.train):
        stored = json.loads(json.dumps(to_dict(cfg)))
        assert _from_dict(type(cfg), stored) == cfg


def test_model_randomisation_on_the_single_model_backend_is_a_config_error() -> None:
    """friction / base_mass write per-world MuJoCo-Warp arrays: refused when the config is built, not
    when the env's randomizer is (so train.py and play.py stop in one line before any env)."""
    dr = resolve_task("hexapod_flat_dr", num_envs=2)
    for name in ("friction", "base_mass"):
        with pytest.raises(ValueError, match=rf"^randomization.{name} = True needs sim.backend = 'mujoco_warp'"):
            with_overrides(dr.env, {**{f"randomization.{o}": False for o in ("friction", "base_mass") if o != name},
                                    "sim.backend": "mujoco_c"})
    kept = with_overrides(dr.env, {"randomization.friction": False, "randomization.base_mass": False,
                                   "sim.backend": "mujoco_c"})
    assert kept.randomization.push and kept.sim.backend == "mujoco_c"  # the other terms run on either backend


def test_overrides_of_one_section_are_checked_together_in_any_order() -> None:
    """A block size and the wave length it must hold: either order works, as on the command line."""
    from hexwarp.tasks import get_task

    rough = get_task("hexapod_rough").env
    pairs = [("terrain.block_size", (4.0, 4.0)), ("terrain.wave_wavelength", 4.0)]
    for ordered in (pairs, pairs[::-1]):
        cfg = with_overrides(rough, dict(ordered))
        assert (cfg.terrain.block_size, cfg.terrain.wave_wavelength) == ((4.0, 4.0), 4.0)
    with pytest.raises(ValueError, match="must hold whole wave periods"):
        with_overrides(rough, {"terrain.block_size": (4.0, 4.0)})  # alone it still fails, with the reason
    with pytest.raises(KeyError, match="given a value as well as fields"):
        with_overrides(rough, {"sim": {}, "sim.dt": 0.002})


def test_surface_measured_heightfield_contacts_on_mujoco_c_are_a_config_error() -> None:
    """MuJoCo C collides heightfields as prisms only: on terrain it needs the prism setting, said in one line;
    on flat ground (a plane) the setting does not matter."""
    rough = resolve_task("hexapod_rough", num_envs=2)
    with pytest.raises(ValueError, match=r"^sim.contact.heightfield_contacts = 'direct' needs sim.backend = "
                                         r"'mujoco_warp'.*heightfield_contacts=prism"):
        with_overrides(rough.env, {"sim.backend": "mujoco_c"})
    with pytest.raises(ValueError, match=r"^sim.contact.heightfield_contacts = 'surface' needs sim.backend"):
        with_overrides(rough.env, {"sim.backend": "mujoco_c", "sim.contact.heightfield_contacts": "surface"})
    prism = with_overrides(rough.env, {"sim.backend": "mujoco_c", "sim.contact.heightfield_contacts": "prism"})
    assert prism.sim.contact.heightfield_contacts == "prism"
    flat = with_overrides(resolve_task("hexapod_flat", num_envs=2).env, {"sim.backend": "mujoco_c"})
    assert flat.sim.contact.heightfield_contacts == "direct"
    with pytest.raises(ValueError, match=r"^sim.contact.heightfield_contacts = 'prisms'"):
        with_overrides(rough.env, {"sim.contact.heightfield_contacts": "prisms"})
