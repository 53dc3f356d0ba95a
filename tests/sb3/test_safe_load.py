"""Safe loading: a saved model's pickled entries are rebuilt from plain data, never unpickled.

A "malicious" zip is a zip saved by ``make_agdc_sac`` with one ``data`` entry replaced by a
pickle whose ``__reduce__`` creates a marker file (a stand-in for arbitrary code). The safe
default must never create the marker; ``trusted=True`` (SB3's own loading) does.
"""

from __future__ import annotations

import base64
import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import SAC

import gdc_envs  # noqa: F401
from gdc_wrappers.cli import main
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.sb3 import AGDCSAC, GDCState, load_agdc_sac, make_agdc_sac
from gdc_wrappers.sb3.safe_load import (
    PLAIN_KEY,
    RefusedModelError,
    load_model,
    read_data,
    serialized_keys,
)

ENV_ID = "GDC/OptimalTrap-v0"
CFG = GDCConfig(c=0.0, warmup_steps=5)
SMALL = {"policy_kwargs": {"net_arch": [16, 16]}, "batch_size": 32, "buffer_size": 500}
OBS = np.random.default_rng(0).uniform(-1, 1, size=(16, 2)).astype(np.float32)


class Touch:
    """Unpickling this creates ``path``: any code could run there instead."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self) -> tuple[Any, tuple[Path]]:
        return (Path.touch, (self.path,))


def rewrite(src: Path, dst: Path, edit: Any) -> Path:
    """Copy the zip ``src`` to ``dst`` with ``edit(data)`` applied to its ``data`` JSON."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            raw = zin.read(item.filename)
            if item.filename == "data":
                data = json.loads(raw)
                edit(data)
                raw = json.dumps(data).encode()
            zout.writestr(item, raw)
    return dst


def poisoned(src: Path, dst: Path, key: str, marker: Path) -> Path:
    """``src`` with entry ``key`` (kept or added) holding a pickle that creates ``marker``."""

    def edit(data: dict[str, Any]) -> None:
        entry = dict(data[key]) if isinstance(data.get(key), dict) else {":type:": "x"}
        entry[":serialized:"] = base64.b64encode(pickle.dumps(Touch(marker))).decode()
        data[key] = entry

    return rewrite(src, dst, edit)


def predictions(model: Any) -> np.ndarray:
    return model.predict(OBS, deterministic=True)[0]


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> tuple[AGDCSAC, Path]:
    model = make_agdc_sac(gym.make(ENV_ID), CFG, seed=0, learning_starts=40, **SMALL)
    model.learn(80)
    assert model.gdc_state.controller.n_updates > CFG.warmup_steps
    path = tmp_path_factory.mktemp("saved") / "agdc.zip"
    model.save(path)
    return model, path


@pytest.fixture
def no_unpickling(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("something was unpickled")

    monkeypatch.setattr(cloudpickle, "loads", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)


def test_the_payload_is_live(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    pickle.loads(pickle.dumps(Touch(marker)))
    assert marker.exists()


def test_round_trip_unpickles_nothing_and_trains_on(saved, no_unpickling, monkeypatch) -> None:
    model, path = saved
    assert PLAIN_KEY not in model.__dict__  # the plain copies exist only while saving
    loaded = load_agdc_sac(path, env=gym.make(ENV_ID))
    no_env = AGDCSAC.load(path)
    for other in (loaded, no_env):
        np.testing.assert_array_equal(predictions(other), predictions(model))
        assert other.gdc_state.state_dict() == model.gdc_state.state_dict()
        assert other.gdc_config == model.gdc_config and other.replay_buffer.attached
        assert other.observation_space == model.observation_space
        assert other.action_space == model.action_space
        assert other.train_freq == model.train_freq
        assert other.replay_buffer_kwargs == model.replay_buffer_kwargs
        assert other.policy_class is model.policy_class
        assert PLAIN_KEY not in other.__dict__
    monkeypatch.undo()
    before = loaded.gdc_state.controller.n_updates
    loaded.learn(30, reset_num_timesteps=False)
    assert loaded.gdc_state.controller.n_updates > before


def test_a_zip_saved_by_this_code_still_loads_with_plain_sb3(saved) -> None:
    model, path = saved
    plain = SAC.load(path, env=gym.make(ENV_ID))  # SB3's own (unpickling) loader
    assert isinstance(plain.gdc_state, GDCState)
    assert plain.gdc_state.state_dict() == model.gdc_state.state_dict()


def test_every_pickled_entry_replaced_by_a_payload_runs_nothing(saved, tmp_path: Path) -> None:
    model, path = saved
    keys = serialized_keys(read_data(path))
    assert {"policy_class", "lr_schedule", "gdc_state", "observation_space"} <= set(keys)
    for key in [*keys, "evil", PLAIN_KEY]:
        marker = tmp_path / f"ran-{key}"
        bad = poisoned(path, tmp_path / f"{key}.zip", key, marker)
        if key in ("evil", PLAIN_KEY):  # not a field the loader rebuilds: refused, and named
            with pytest.raises(RefusedModelError, match=rf"{key}.*trusted=True"):
                AGDCSAC.load(bad, env=gym.make(ENV_ID))
        else:  # a known field: rebuilt from plain data, the payload is ignored
            loaded = AGDCSAC.load(bad, env=gym.make(ENV_ID))
            np.testing.assert_array_equal(predictions(loaded), predictions(model))
            assert loaded.gdc_state.state_dict() == model.gdc_state.state_dict()
        assert not marker.exists(), key


def test_trusted_loading_runs_the_payload(saved, tmp_path: Path) -> None:
    _, path = saved
    marker = tmp_path / "ran-lr"
    bad = poisoned(path, tmp_path / "lr.zip", "lr_schedule", marker)
    AGDCSAC.load(bad, env=gym.make(ENV_ID), trusted=True)  # SB3 recomputes lr_schedule
    assert marker.exists()
    # A gdc_state that does not unpickle to a GDCState is an error, not a fresh controller.
    marker = tmp_path / "ran-state"
    bad = poisoned(path, tmp_path / "state.zip", "gdc_state", marker)
    with pytest.raises(ValueError, match="gdc_state"):
        load_agdc_sac(bad, env=gym.make(ENV_ID), trusted=True)
    assert marker.exists()


def test_trusted_pickled_state_with_bad_values_is_an_error(saved, tmp_path: Path) -> None:
    model, path = saved
    state = GDCState.from_state_dict(model.gdc_state.state_dict())
    bad_state = state.state_dict()
    bad_state["controller"]["cost_ema"] = None  # was a TypeError: SB3 warned, fresh controller
    state.__getstate__ = lambda: bad_state  # type: ignore[method-assign]
    payload = base64.b64encode(cloudpickle.dumps(state)).decode()

    def edit(data: dict[str, Any]) -> None:
        data["gdc_state"][":serialized:"] = payload

    bad = rewrite(path, tmp_path / "bad.zip", edit)
    with pytest.raises(ValueError, match="cost_ema"):
        load_agdc_sac(bad, env=gym.make(ENV_ID), trusted=True)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("kappa0", float("nan")),
        ("kappa0", -1.0),
        ("kappa0", 1e9),
        ("cost_ema", float("inf")),
        ("kappa_max", -1.0),
        ("n_updates", -1),
        ("n_kappa_seen", -2),
        ("reservoir", [float("nan")]),
    ],
)
def test_tampered_plain_controller_state_is_refused(saved, tmp_path, field, value) -> None:
    _, path = saved

    def edit(data: dict[str, Any]) -> None:
        data[PLAIN_KEY]["gdc_state"]["controller"][field] = value

    bad = rewrite(path, tmp_path / "tampered.zip", edit)
    with pytest.raises(RefusedModelError, match=rf"gdc_state.*{field}"):
        AGDCSAC.load(bad, env=gym.make(ENV_ID))


def test_tampered_generator_state_is_refused(saved, tmp_path) -> None:
    _, path = saved

    def edit(data: dict[str, Any]) -> None:
        data[PLAIN_KEY]["gdc_state"]["risk_state"] = [1, 2, 300]

    bad = rewrite(path, tmp_path / "tampered.zip", edit)
    with pytest.raises(RefusedModelError, match="risk_state"):
        AGDCSAC.load(bad, env=gym.make(ENV_ID))


def _schedule(history: Any) -> Any:
    return history[:, 0, 0] * 0 + 0.5


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"learning_rate": lambda progress: 1e-3 * progress}, "learning_rate"),
        ({"replay_buffer_kwargs": {"curvature_schedule": _schedule}}, "curvature_schedule"),
    ],
)
def test_objects_without_a_plain_form_are_refused(tmp_path, kwargs, named) -> None:
    model = make_agdc_sac(gym.make(ENV_ID), CFG, seed=0, learning_starts=10, **SMALL, **kwargs)
    model.save(tmp_path / "m.zip")
    with pytest.raises(RefusedModelError, match=rf"{named}.*trusted=True"):
        AGDCSAC.load(tmp_path / "m.zip", env=gym.make(ENV_ID))
    trusted = AGDCSAC.load(tmp_path / "m.zip", env=gym.make(ENV_ID), trusted=True)
    np.testing.assert_array_equal(predictions(trusted), predictions(model))


def test_plain_sb3_zips_need_trust_to_train_but_load_for_prediction(tmp_path) -> None:
    model = SAC("MlpPolicy", gym.make(ENV_ID), seed=0, learning_starts=10, **SMALL)
    model.learn(20)
    path = tmp_path / "sac.zip"
    model.save(path)
    with pytest.raises(RefusedModelError, match="train_freq"):
        load_model(SAC, path, env=gym.make(ENV_ID))
    with pytest.raises(RefusedModelError, match=r"observation_space.*env="):
        load_model(SAC, path, predict_only=True)
    with pytest.raises(RefusedModelError, match="does not match"):
        load_model(SAC, path, predict_only=True, spaces_from=gym.make("Pendulum-v1"))
    loaded = load_model(SAC, path, predict_only=True, spaces_from=gym.make(ENV_ID))
    np.testing.assert_array_equal(predictions(loaded), predictions(model))


# ------------------------------------------------------------------------------ CLI
def _one_line_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as info:
        main(argv)
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert info.value.code == 2 and len(err) == 1, err
    return err[0]


def test_gdc_eval_refuses_a_malicious_zip_unless_trusted(saved, tmp_path, capsys) -> None:
    _, path = saved
    marker = tmp_path / "ran"
    bad = poisoned(path, tmp_path / "malicious.zip", "evil", marker)
    line = _one_line_exit_2(["eval", "--model", str(bad), "--episodes", "1"], capsys)
    assert "evil" in line and "--trust-model" in line and not marker.exists()
    assert main(["eval", "--model", str(path), "--episodes", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 1
    assert main(["eval", "--model", str(bad), "--episodes", "1", "--trust-model"]) == 0
    assert marker.exists()  # the old behaviour: SB3 unpickled the file


def test_gdc_verify_refuses_a_malicious_zip_unless_trusted(saved, tmp_path, capsys, monkeypatch):
    import gdc_theory.report

    class Report:
        claims: list[Any] = []
        seconds = 0.0

        def to_table(self) -> str:
            return "table"

    loaded: list[Any] = []
    monkeypatch.setattr(
        gdc_theory.report, "verify", lambda critic, *a, **k: loaded.append(critic) or Report()
    )
    _, path = saved
    marker = tmp_path / "ran"
    bad = poisoned(path, tmp_path / "malicious.zip", "evil", marker)
    line = _one_line_exit_2(["verify", "--model", str(bad)], capsys)
    assert "evil" in line and not marker.exists() and not loaded
    assert main(["verify", "--model", str(path)]) == 0 and loaded  # safe load of a good zip
    assert main(["verify", "--model", str(bad), "--trust-model"]) == 0
    assert marker.exists()


def test_gdc_eval_loads_plain_sb3_and_sac_lagrangian_zips_safely(tmp_path, no_unpickling):
    from gdc_wrappers.baselines import SACLagrangian
    from gdc_wrappers.cli.eval import load_agent

    for variant, algorithm in (("sac", SAC), ("sac-lag", SACLagrangian)):
        model = algorithm("MlpPolicy", gym.make(ENV_ID), seed=0, learning_starts=10, **SMALL)
        model.save(tmp_path / f"{variant}.zip")
        agent = load_agent(tmp_path / f"{variant}.zip", variant, env_id=ENV_ID)
        assert type(agent) is algorithm
        np.testing.assert_array_equal(predictions(agent), predictions(model))


def test_sac_lagrangian_round_trip_unpickles_nothing_and_trains_on(tmp_path, monkeypatch):
    """SAC-Lagrangian saves the same plain copies and loads (for training) without unpickling."""
    from gdc_wrappers.baselines import SACLagrangian

    model = SACLagrangian("MlpPolicy", gym.make(ENV_ID), seed=0, learning_starts=10, **SMALL)
    model.learn(40)
    path = tmp_path / "lag.zip"
    model.save(path)
    marker = tmp_path / "ran"
    bad = poisoned(path, tmp_path / "bad.zip", "replay_buffer_class", marker)

    def refuse(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("something was unpickled")

    monkeypatch.setattr(cloudpickle, "loads", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    for file in (path, bad):
        loaded = SACLagrangian.load(file, env=gym.make(ENV_ID))
        np.testing.assert_array_equal(predictions(loaded), predictions(model))
        assert float(loaded.lagrange.value) == pytest.approx(float(model.lagrange.value))
    assert not marker.exists()
    monkeypatch.undo()
    loaded.learn(20, reset_num_timesteps=False)
    assert loaded.num_timesteps >= 60
