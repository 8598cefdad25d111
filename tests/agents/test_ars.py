"""PairedARS (agents/ars.py): candidates on common episodes, the zero start, resume, the time budget."""

from __future__ import annotations

import csv
import io
import json
import os

import numpy as np
import pytest
import torch as th
from tiny import N_ACT, N_OBS, as_set, train_args

from raukf_gym.cli import main as cli_main


def _ars(env_cfg: str, n_envs: int = 8, n_delta: int = 2, seed: int = 0, **kwargs):
    from raukf_gym.agents.ars import PairedARS
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from raukf_gym.envs.config import env_config_from
    from raukf_gym.envs.sb3 import SB3VecEnvAdapter
    from raukf_gym.envs.vector_env import RAUKFVectorEnv

    venv = VecNormalize(VecMonitor(SB3VecEnvAdapter(RAUKFVectorEnv(num_envs=n_envs, config=env_config_from(env_cfg)))), norm_reward=False)
    return PairedARS("LinearPolicy", venv, n_delta=n_delta, seed=seed, policy_kwargs={"with_bias": True}, device="cpu", **kwargs)


class _Steps:
    """A stand-in for SB3's callback list that never stops training."""

    def on_rollout_start(self):
        pass

    def on_rollout_end(self):
        pass

    def on_step(self) -> bool:
        return True


def test_every_candidate_of_an_update_runs_the_same_episodes(tiny_env_config):
    model = _ars(tiny_env_config)  # 4 candidates x 2 episodes
    w = th.as_tensor(np.random.default_rng(1).normal(scale=0.3, size=model.n_params), dtype=th.float32)
    same = model.evaluate_candidates(th.stack([w] * 4), _Steps())
    # one policy on the same episodes: the same return, exactly; not action 0's (0 by episode_gain)
    assert len(set(same.tolist())) == 1 and same[0].item() != 0.0
    assert model.num_timesteps == 8 * 10  # every slot's 10-step episode counted
    zero = model.evaluate_candidates(th.zeros(4, model.n_params), _Steps())
    np.testing.assert_array_equal(zero.numpy(), np.zeros(4))  # action 0 is the reward's reference
    mixed = model.evaluate_candidates(th.stack([w, -w, w, -w]), _Steps())
    assert mixed[0] == mixed[2] and mixed[1] == mixed[3] and mixed[0] != mixed[1]
    assert model.episode_seeds(0) == [1_000_000_000, 1_000_000_001] and model.episode_seeds(1)[0] == 1_000_000_002  # fresh episodes per update
    assert _ars(tiny_env_config, seed=3).episode_seeds(0)[0] == 1_030_000_000  # above every suite's seeds, per training seed


def test_the_search_starts_at_action_zero_and_a_loaded_model_continues_from_its_weights(tiny_env_config):
    from raukf_gym.agents.ars import PairedARS
    from raukf_gym.agents.train import zero_mean_action

    model = _ars(tiny_env_config)
    obs = np.random.default_rng(0).normal(size=(5, N_OBS)).astype(np.float32)
    a, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a, np.zeros((5, N_ACT)))
    w = th.as_tensor(np.random.default_rng(2).normal(size=model.n_params), dtype=th.float32)
    model.weights = w.clone()
    model.policy.load_from_vector(w)
    buf = io.BytesIO()
    model.save(buf)
    loaded = PairedARS.load(io.BytesIO(buf.getvalue()), device="cpu")
    np.testing.assert_array_equal(loaded.weights.numpy(), w.numpy())  # the search goes on from here, not from zero
    assert np.all(np.abs(loaded.predict(obs, deterministic=True)[0]) <= 1.0)  # clipped to the action box
    zero_mean_action(loaded)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], np.zeros((5, N_ACT)))
    assert not loaded.weights.any()


def test_a_false_from_the_callback_ends_training_after_the_update(tiny_env_config):
    model = _ars(tiny_env_config)
    from stable_baselines3.common.callbacks import BaseCallback

    class Stop(BaseCallback):
        def _on_step(self) -> bool:
            return False

    model.learn(total_timesteps=10_000, callback=Stop())
    assert model._n_updates == 1 and model.num_timesteps == 80
    warmed = _ars(tiny_env_config, obs_warmup=True)
    warmed.learn(total_timesteps=10_000, callback=Stop())
    # one rollout of action 0 first (its steps counted), then the update's: VecNormalize saw both
    assert warmed._n_updates == 1 and warmed.num_timesteps == 160 and warmed.env.obs_rms.count > 160
    assert model.env.obs_rms.count < warmed.env.obs_rms.count


def test_ars_trains_selects_and_evaluates_through_the_cli(tmp_path, tiny_env_config, monkeypatch):
    from raukf_gym.evaluation import JumpGuardPolicy, LearnedPolicy

    guarded = []  # a run trained without the guard is validated and selected without it
    monkeypatch.setattr(JumpGuardPolicy, "mask", lambda self, *a, **k: guarded.append(self) or np.zeros(len(a[0]), bool))

    ars = ["algo=ars", "name=tiny_ars", "normalize_reward=false", "algo_kwargs={n_delta: 1, policy_kwargs: {with_bias: true}}"]
    run = os.path.join(tmp_path, "tiny_ars")
    args = [a for a in train_args(tiny_env_config) if not a.startswith(("algo_kwargs", "name"))] + ars
    assert cli_main(["train", *as_set(args), "--out", run, "--quiet"]) == 0
    assert json.load(open(os.path.join(run, "manifest.json")))["policies"]["final"]["algo"] == "ars"
    rows = list(csv.DictReader(open(os.path.join(run, "metrics.csv"))))
    assert float(rows[0]["ratio_to_reference"]) == 1.0 and int(rows[-1]["timesteps"]) >= 256  # the zero start is action 0
    pol = LearnedPolicy(run)
    assert type(pol.model).__name__ == "PairedARS" and pol.model.policy.action_net[0].bias is not None
    assert cli_main(["select", run, "--seeds", "2", "--quiet"]) == 0
    assert [r["candidate"] for r in csv.DictReader(open(os.path.join(run, "selection.csv")))][0] == "untrained"
    assert cli_main(["train", "--resume", run, "--set", "total_timesteps=384", "--quiet"]) == 0
    assert json.load(open(os.path.join(run, "run.json")))["timesteps"] >= 384
    assert not guarded


@pytest.mark.parametrize("n_envs, n_delta", [(6, 2), (4, 0), (4, "two")])
def test_ars_needs_n_envs_a_multiple_of_its_candidates(tmp_path, capsys, tiny_env_config, n_envs, n_delta):
    out = tmp_path / "run"
    argv = ["algo=ars", f"n_envs={n_envs}", f"algo_kwargs={{n_delta: {n_delta}}}", f"env_config={tiny_env_config}"]
    assert cli_main(["train", *as_set(argv), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: n_envs = ") and err.count("\n") == 1 and "multiple of 2 n_delta" in err, err
    assert not out.exists()


def test_the_guard_in_the_rollouts_tops_the_threshold_on_the_rows_it_masks_and_reads_raw_observations(tiny_env_config, monkeypatch):
    """``guard_nis_jump=J``: every candidate's actions pass through the NIS-jump guard's mask on
    the raw (not normalised) observations, and a masked row's chi2_threshold goes to +1 (the top
    of its range); the other entries and rows keep the candidate's action. With J so large that
    no jump reaches it, the returns are those of the search without the guard."""
    from raukf_gym.envs.config import env_config_from
    from raukf_gym.evaluation import JumpGuardPolicy

    col = env_config_from(tiny_env_config).action.learned().index("chi2_threshold")
    w = th.as_tensor(np.random.default_rng(2).normal(scale=0.3, size=_ars(tiny_env_config).n_params), dtype=th.float32)
    plain = _ars(tiny_env_config).evaluate_candidates(th.stack([w, -w, w, -w]), _Steps())
    never = _ars(tiny_env_config, guard_nis_jump=1e6).evaluate_candidates(th.stack([w, -w, w, -w]), _Steps())
    np.testing.assert_array_equal(never.numpy(), plain.numpy())

    model = _ars(tiny_env_config, guard_nis_jump=6.3)
    seen, sent = [], []

    def mask(self, observation, episode_start=None):
        raw = model._vec_normalize_env.get_original_obs()
        assert observation is raw or np.array_equal(observation, raw)
        seen.append(np.array(observation))
        on = np.zeros(len(observation), bool)
        on[len(seen) % 2] = True  # slot 1 on odd calls, slot 0 on even ones
        return on

    monkeypatch.setattr(JumpGuardPolicy, "mask", mask)
    step_async = model.env.step_async
    monkeypatch.setattr(model.env, "step_async", lambda actions: (sent.append(np.array(actions)), step_async(actions))[1])
    model.evaluate_candidates(th.zeros(4, model.n_params), _Steps())
    assert len(sent) == len(seen) == 10  # one mask a decision, 10 decisions an episode
    for k, a in enumerate(sent, start=1):
        slot = k % 2
        assert a[slot, col] == 1.0 and np.count_nonzero(a) == 1, a  # action 0 everywhere else
    assert not np.allclose(seen[0], model._vec_normalize_env.normalize_obs(seen[0]))  # raw, not normalised


@pytest.mark.parametrize("guard", [1.0, -3])
def test_a_guard_ratio_of_one_or_less_is_one_line_and_writes_nothing(tmp_path, capsys, tiny_env_config, guard):
    out = tmp_path / "run"
    argv = ["algo=ars", "n_envs=4", f"algo_kwargs={{n_delta: 1, guard_nis_jump: {guard}}}", f"env_config={tiny_env_config}"]
    assert cli_main(["train", *as_set(argv), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: algo_kwargs = ") and err.count("\n") == 1 and "guard_nis_jump" in err and "> 1" in err, err
    assert not out.exists()


def test_a_run_trained_with_the_guard_is_validated_and_selected_with_it(tmp_path, tiny_env_config, monkeypatch):
    """``guard_nis_jump=J``: the validation during training and ``raukf-gym select`` score every
    candidate and the action-0 reference inside the NIS-jump guard of ratio J (the guard's mask runs
    on their decisions); a run trained without it is scored without it (the CLI test above)."""
    from raukf_gym.agents.common import load_args
    from raukf_gym.agents.select_best import score_policy
    from raukf_gym.agents.train import Args, scored_policy

    from raukf_gym.evaluation import JumpGuardPolicy

    ratios = []
    mask = JumpGuardPolicy.mask

    def recording(self, observation, episode_start=None):
        if type(self.inner).__name__ != "_NoPolicy":  # not the rollouts' own guard
            ratios.append(self.nis_ratio)
        return mask(self, observation, episode_start)

    monkeypatch.setattr(JumpGuardPolicy, "mask", recording)
    args = [a for a in train_args(tiny_env_config) if not a.startswith(("algo_kwargs", "name"))]
    args += ["algo=ars", "name=guarded", "normalize_reward=false", "algo_kwargs={n_delta: 1, guard_nis_jump: 6.3}"]
    run = os.path.join(tmp_path, "guarded")
    assert cli_main(["train", *as_set(args), "--out", run, "--quiet"]) == 0
    assert set(ratios) == {6.3}  # the validation's guard
    rows = list(csv.DictReader(open(os.path.join(run, "metrics.csv"))))
    assert float(rows[0]["ratio_to_reference"]) == 1.0  # the untrained policy is the reference, both guarded
    for key in ("reference", "final"):
        ratios.clear()
        score_policy(run, key, 1, None)
        assert set(ratios) == {6.3}, (key, ratios)
    inner = object()
    assert scored_policy(inner, load_args(Args, {}, []), None) is inner
