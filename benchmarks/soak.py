"""Soak: extreme faults and random extreme actions at B = 256, then every bad input.

    python benchmarks/soak.py [--minutes 4] [--num-envs 256] [--out results/reliability.md] [--quick]

Part 1 runs the natively batched vector env with the most hostile distribution the config
allows: a fault in every episode (every kind, on one or all axes, 10x the training sizes),
initial errors up to 180 deg, fast tumbles, 0.3-3x gyro noise, and actions drawn at random with
a third of them at the range ends and a tenth far outside [-1, 1] (they are clipped). It counts
episodes, exceptions, non-finite observations or rewards, numerically diverged episodes and lost
ones (final attitude error above ``metrics.LOST_BOUND_DEG``), and the process's memory (RSS)
at the start and the end. Part 2 feeds every bad input of ``benchmarks/bad_inputs.py`` to the
command line and tables the one line each gives, its exit status and whether a file appeared.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
import traceback

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
sys.path.insert(0, os.path.join(REPO, "benchmarks"))

from bad_inputs import CASES, PWNED, expand, prepare, run_case, snapshot  # noqa: E402

from raukf_gym.atomic import write_text_atomic  # noqa: E402
from raukf_gym.metrics import LOST_BOUND_DEG  # noqa: E402

EXTREME = {
    "randomize": {
        "initial_error_deg": [0.0, 180.0],
        "mag_bias_nT": [0.0, 20000.0],
        "mag_sigma_nT": [50.0, 3000.0],
        "gyro_noise_scale": [0.3, 3.0],
        "gyro_bias_deg_h": [0.0, 10.0],
        "tumble_rad_s": [0.0, 0.05],
        "faults": {
            "probability": 1.0,
            "kinds": ["mag_bias_step", "mag_drift", "mag_noise", "mag_spikes", "mag_stuck", "mag_zero", "mag_scale", "mag_dropout", "gyro_bias_step"],
            "kind_weights": {},
            "axes": ["x", "y", "z", "all"],
            "start_fraction": [0.05, 0.9],
            "duration_s": [10.0, 5000.0],
            "gyro_duration_s": [100.0, 15000.0],
            "bias_step_nT": [2000.0, 300000.0],
            "drift_nT_s": [10.0, 2000.0],
            "noise_nT": [1000.0, 100000.0],
            "spike_nT": [3000.0, 300000.0],
            "scale": [0.05, 0.99],
            "gyro_bias_step_deg_h": [1.0, 200.0],
        },
    },
    "reward": {"kind": "relative_log"},  # the default reward runs the paper reference filter too: twice the filters
}


def rss_mib() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def extreme_actions(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    a = rng.uniform(-1.0, 1.0, (n, k))
    ends = rng.random((n, k)) < 1 / 3
    a[ends] = rng.choice([-1.0, 1.0], int(ends.sum()))
    far = rng.random((n, k)) < 0.1
    a[far] = rng.uniform(-50.0, 50.0, int(far.sum()))
    return a.astype(np.float32)


def soak(num_envs: int, seconds: float, episode_s: float, seed: int) -> dict:
    from raukf_gym.envs.vector_env import RAUKFVectorEnv

    rss0 = rss_mib()
    venv = RAUKFVectorEnv(num_envs=num_envs, config=None, episode_duration_s=episode_s, **EXTREME)
    rng = np.random.default_rng(seed)
    stats = {"episodes": 0, "env_steps": 0, "exceptions": 0, "nonfinite_obs": 0, "nonfinite_reward": 0, "diverged": 0, "lost": 0, "first_exception": ""}
    final_err = []
    obs, _ = venv.reset(seed=seed)
    t0 = time.time()
    rss_peak = rss_mib()
    while time.time() - t0 < seconds:
        try:
            obs, reward, term, trunc, info = venv.step(extreme_actions(rng, num_envs, venv.single_action_space.shape[0]))
        except Exception:  # counted, not raised: the soak reports what breaks
            stats["exceptions"] += 1
            stats["first_exception"] = stats["first_exception"] or traceback.format_exc(limit=3).strip().splitlines()[-1]
            obs, _ = venv.reset()
            continue
        stats["env_steps"] += num_envs
        stats["nonfinite_obs"] += int((~np.isfinite(obs)).any(axis=1).sum())
        stats["nonfinite_reward"] += int((~np.isfinite(reward)).sum())
        done = term | trunc
        if done.any():
            if "rss_first_round_mib" not in stats:
                stats["rss_first_round_mib"] = rss_mib()  # after the first episodes ended: allocation and compilation done
            fi = info["final_info"]
            for i in np.flatnonzero(done):
                stats["episodes"] += 1
                stats["diverged"] += int(fi["diverged"][i])
                err = float(fi["attitude_error_deg"][i])
                final_err.append(err)
                stats["lost"] += int(bool(fi["diverged"][i]) or not err <= LOST_BOUND_DEG)
        rss_peak = max(rss_peak, rss_mib())
    stats.update(wall_s=time.time() - t0, rss_start_mib=rss0, rss_end_mib=rss_mib(), rss_peak_mib=rss_peak)
    e = np.array(final_err) if final_err else np.array([np.nan])
    stats["final_error_deg_quantiles"] = {q: float(np.nanquantile(e, q)) for q in (0.5, 0.9, 0.99)}
    return stats


def bad_input_table(tmp: str, every: int = 1) -> list[dict]:
    """Train a tiny run (the cases need one), then run every case (every ``every``-th: a smoke run)."""
    from raukf_gym.cli import main

    env = os.path.join(tmp, "env.yaml")
    with open(env, "w") as fh:
        fh.write("episode_duration_s: 1000.0\n")
    suite = os.path.join(tmp, "validation.yaml")
    with open(suite, "w") as fh:  # a one-scenario validation suite of the tiny episodes
        fh.write(f"env_config: {env}\nseeds: 2\nscenarios:\n  - {{name: nominal, duration_s: 1000.0, randomize: {{faults: {{probability: 0.0}}}}, nominal: true}}\n")
    run_dir = os.path.join(tmp, "tiny_run")
    args = ["env_config=" + env, "eval_suite=" + suite, "n_envs=4", "total_timesteps=128", "eval_every_steps=128", "eval_seeds=2", "checkpoint_every_steps=128",
            "progress_bar=false", "algo_kwargs={n_steps: 32, batch_size: 64, n_epochs: 1}"]  # fmt: skip
    assert main(["train", *[x for a in args for x in ("--set", a)], "--out", run_dir, "--quiet"]) == 0
    ph = prepare(os.path.join(tmp, "bad"), run_dir)
    rows = []
    for case, words in CASES[::every]:
        cwd = tempfile.mkdtemp(dir=tmp, prefix="cwd-")
        roots = [ph["tmp"], cwd, run_dir]
        before = [snapshot(r) for r in roots]
        rc, err = run_case(expand(case, ph), cwd)
        wrote = [snapshot(r) for r in roots] != before
        line = err.strip().splitlines()[-1] if err.strip() else ""
        shown = line.replace(ph["tmp"], "TMP").replace(run_dir, "RUN")
        ok = rc == 2 and err.count("\n") == 1 and err.startswith("error: ") and not wrote and all(w.format(**ph) in err for w in words)
        rows.append({"case": case.replace("{", "").replace("}", ""), "rc": rc, "error": shown, "lines": err.count("\n"), "wrote": wrote, "ok": ok})
    rows.append(
        {
            "case": "(a pickle that runs code when loaded, see tampered_run)",
            "rc": "-",
            "error": "never unpickled" if not os.path.exists(os.path.join(ph["tmp"], PWNED)) else "UNPICKLED",
            "lines": "-",
            "wrote": False,
            "ok": not os.path.exists(os.path.join(ph["tmp"], PWNED)),
        }
    )
    return rows


def report(s: dict, rows: list[dict], command: str, num_envs: int, episode_s: float) -> str:
    q = s["final_error_deg_quantiles"]
    lines = [
        "# Reliability: soak under extreme faults and actions, and bad input",
        "",
        f"Made by `{command}` on {time.strftime('%Y-%m-%d', time.gmtime())}, {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}.",
        "",
        "## Soak",
        "",
        f"Vector env of {num_envs} episodes of {episode_s:g} s (100-s decisions), a fault in every episode (every kind, one or all axes, up to 10x the "
        "training sizes: magnetometer steps to 300 uT, gyro-bias steps to 200 deg/h, scale faults to 0.99), initial errors to 180 deg, tumbles "
        "to 0.05 rad/s, magnetometer noise 50-3000 nT; random actions, a third at the range ends and a tenth far outside [-1, 1]; the paper "
        "reference filter runs beside each (the default reward). `benchmarks/soak.py` has the distribution.",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| wall time | {s['wall_s']:.0f} s |",
        f"| episodes finished | {s['episodes']:,} |",
        f"| env steps (decisions, all envs) | {s['env_steps']:,} |",
        f"| exceptions | {s['exceptions']}{' (' + s['first_exception'] + ')' if s['exceptions'] else ''} |",
        f"| observations with a non-finite entry | {s['nonfinite_obs']} |",
        f"| non-finite rewards | {s['nonfinite_reward']} |",
        f"| numerically diverged episodes (terminated) | {s['diverged']} ({s['diverged'] / max(s['episodes'], 1):.1%}) |",
        f"| lost episodes (diverged, or final attitude error > {LOST_BOUND_DEG:g} deg) | {s['lost']} ({s['lost'] / max(s['episodes'], 1):.1%}) |",
        f"| final attitude error, median / 90 % / 99 % | {q[0.5]:.3g} / {q[0.9]:.3g} / {q[0.99]:.3g} deg |",
        f"| RSS at start / after the first episodes / end / peak | {s['rss_start_mib']:.0f} / {s.get('rss_first_round_mib', float('nan')):.0f} / "
        f"{s['rss_end_mib']:.0f} / {s['rss_peak_mib']:.0f} MiB |",
        "",
        "Lost episodes are the filter's answer to what it cannot ride out: the filter's R is built for 300 nT while the soak's noise reaches "
        "3000 nT, where the Q adaptation runs away (docs/algorithm.md, section 10; RAUKF-v2 no longer tells the filter the true noise; the RAUKF-v0 "
        "soak, whose filter knew it, lost 5.9 %), faults up to 10x the trained sizes, and random actions that include thresholds "
        "of 1 (most samples flagged, R inflated) and gamma 1. The env reports them, every evaluation counts them, none of them is an error of the code.",
        "",
        "## Bad input",
        "",
        "Each case runs in a fresh working directory; 'wrote' says whether any file appeared or changed there, in the inputs or in the run "
        "directory (TMP and RUN stand for the temporary directory and a trained run). Required: exit status 2, one line starting with "
        "`error:`, nothing written.",
        "",
        "| command | exit | lines | wrote | the line it prints | ok |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| `raukf-gym {r['case']}` | {r['rc']} | {r['lines']} | {'yes' if r['wrote'] else 'no'} | {r['error'].replace('|', '/')} | {'ok' if r['ok'] else 'FAIL'} |"
        )
    n_ok = sum(r["ok"] for r in rows)
    lines += ["", f"{n_ok} of {len(rows)} cases as required.", ""]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=4.0, help="soak wall time (default: %(default)s)")
    ap.add_argument("--num-envs", type=int, default=256)
    ap.add_argument("--episode-s", type=float, default=20000.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=os.path.join(REPO, "results", "reliability.md"))
    ap.add_argument("--quick", action="store_true", help="a smoke run (tests): 16 envs of 2000 s for 4 s, every 8th bad input (tests/test_bad_inputs.py runs them all)")
    a = ap.parse_args()
    if a.quick:
        a.minutes, a.num_envs, a.episode_s = 4 / 60, 16, 2000.0
    command = "python benchmarks/soak.py " + " ".join(sys.argv[1:])
    s = soak(a.num_envs, a.minutes * 60.0, a.episode_s, a.seed)
    print(f"soak: {s['episodes']} episodes, {s['exceptions']} exceptions, {s['nonfinite_obs']} non-finite obs, {s['diverged']} diverged, {s['lost']} lost", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        rows = bad_input_table(tmp, every=8 if a.quick else 1)
    write_text_atomic(a.out, report(s, rows, command.strip(), a.num_envs, a.episode_s))
    bad = [r for r in rows if not r["ok"]]
    print(f"bad input: {len(rows) - len(bad)} of {len(rows)} cases as required -> {a.out}")
    return 1 if (bad or s["exceptions"] or s["nonfinite_obs"] or s["nonfinite_reward"]) else 0


if __name__ == "__main__":
    sys.exit(main())
