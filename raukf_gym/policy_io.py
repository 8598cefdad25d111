"""Saved policies: an SB3 model and its observation normalisation, written whole, checked on load.

A run directory holds one or more saved policies, each a set of files (``model.zip`` and, when
the run normalises observations, ``vecnormalize.pkl``; the held-out pick as ``best_model.zip`` and
``best_vecnormalize.pkl``) and one ``manifest.json`` with the SHA-256 of every file of every policy.

- Writing: each file is written to a temporary name and renamed (whole or absent); the manifest
  is rewritten, also atomically, after the files it lists. A checkpoint is a directory
  (``checkpoints/step_<n>/``) built under a temporary name and renamed in one step.
- Loading reads each file once, checks its hash against the manifest, and deserialises those same
  bytes. A file that is missing, truncated or changed since it was written stops the load with a
  one-line :class:`~raukf_gym.validation.ConfigError`.

Security: SB3 models and VecNormalize statistics are pickles, and unpickling runs code. Load only
model directories you trust; the manifest makes sure that a directory is loaded exactly as it
was written, but whoever can write the files can also write the manifest.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import pickle
import shutil
import tempfile
from dataclasses import dataclass
from typing import Any, NamedTuple

from raukf_gym.atomic import write_bytes_atomic, write_json_atomic
from raukf_gym.validation import ConfigError

MANIFEST = "manifest.json"
#: policy name -> (model file, VecNormalize file)
POLICY_FILES = {"final": ("model.zip", "vecnormalize.pkl"), "best": ("best_model.zip", "best_vecnormalize.pkl")}


class Algo(NamedTuple):
    """Where an SB3 algorithm lives and the policy class it trains with."""

    package: str
    class_name: str
    policy: str


#: algorithm name (``algo`` of a training config and of the manifest) -> its :class:`Algo`
ALGOS = {
    "ppo": Algo("stable_baselines3", "PPO", "MlpPolicy"),
    "sac": Algo("stable_baselines3", "SAC", "MlpPolicy"),
    "recurrent_ppo": Algo("sb3_contrib", "RecurrentPPO", "MlpLstmPolicy"),  # an LSTM before the MLP of the actor (item 5's memory)
    "ars": Algo("raukf_gym.agents.ars", "PairedARS", "LinearPolicy"),  # random search over a linear policy, candidates on common episodes
}


def algo_class(algo: str):
    """The SB3 algorithm class of ``algo`` (a key of :data:`ALGOS`)."""
    import importlib

    spec = ALGOS[algo]
    return getattr(importlib.import_module(spec.package), spec.class_name)


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _read_manifest(directory: str) -> dict:
    path = os.path.join(directory, MANIFEST)
    try:
        with open(path) as fh:
            m = json.load(fh)
    except FileNotFoundError:
        return {"policies": {}}
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not a valid manifest ({exc})") from None
    if not isinstance(m, dict) or not isinstance(m.get("policies"), dict):
        raise ConfigError(f"{path}: not a valid manifest (no 'policies' mapping)")
    return m


def _model_bytes(model) -> bytes:
    buf = io.BytesIO()
    model.save(buf)
    return buf.getvalue()


def save_policy(model, vecnorm, directory: str, which: str = "final", algo: str = "ppo") -> dict[str, str]:
    """Save ``model`` (and ``vecnorm``, a VecNormalize or None) as policy ``which`` of ``directory``.

    Returns the files written with their SHA-256. The manifest is updated last.
    """
    model_name, vn_name = POLICY_FILES[which]
    files: dict[str, bytes] = {model_name: _model_bytes(model)}
    if vecnorm is not None:
        files[vn_name] = pickle.dumps(vecnorm)  # VecNormalize drops its venv when pickled
    os.makedirs(directory, exist_ok=True)
    for name, data in files.items():
        write_bytes_atomic(os.path.join(directory, name), data)
    stale = os.path.join(directory, vn_name)
    if vecnorm is None and os.path.exists(stale):
        os.unlink(stale)  # an old statistics file must not pair with this model
    manifest = _read_manifest(directory)
    manifest["policies"][which] = {"algo": algo, "normalized": vecnorm is not None, "files": {n: sha256(d) for n, d in files.items()}}
    write_json_atomic(os.path.join(directory, MANIFEST), manifest)
    return manifest["policies"][which]["files"]


def copy_policy(files: LoadedFiles, directory: str, which: str) -> dict[str, str]:
    """Install verified policy bytes (e.g. a checkpoint's) as policy ``which`` of ``directory``,
    byte for byte; the manifest is updated last. Returns the files written with their SHA-256."""
    model_name, vn_name = POLICY_FILES[which]
    data = {model_name: files.model}
    if files.vecnormalize is not None:
        data[vn_name] = files.vecnormalize
    for name, blob in data.items():
        write_bytes_atomic(os.path.join(directory, name), blob)
    stale = os.path.join(directory, vn_name)
    if files.vecnormalize is None and os.path.exists(stale):
        os.unlink(stale)
    manifest = _read_manifest(directory)
    manifest["policies"][which] = {"algo": files.algo, "normalized": files.vecnormalize is not None, "files": {n: sha256(b) for n, b in data.items()}}
    write_json_atomic(os.path.join(directory, MANIFEST), manifest)
    return manifest["policies"][which]["files"]


def save_checkpoint(model, vecnorm, checkpoints_dir: str, step: int, algo: str = "ppo") -> str:
    """Write ``checkpoints_dir/step_<step>/`` as one atomic rename; returns its path."""
    os.makedirs(checkpoints_dir, exist_ok=True)
    final = os.path.join(checkpoints_dir, f"step_{int(step):012d}")
    tmp = tempfile.mkdtemp(dir=checkpoints_dir, prefix=".tmp-step_")
    try:
        save_policy(model, vecnorm, tmp, "final", algo)
        if os.path.exists(final):
            shutil.rmtree(final)
        os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


@dataclass
class LoadedFiles:
    """The verified bytes of one saved policy."""

    directory: str
    which: str
    algo: str
    model: bytes
    vecnormalize: bytes | None


def with_model(files: LoadedFiles, model) -> LoadedFiles:
    """``files`` with ``model`` in place of its model (the VecNormalize bytes kept as they are)."""
    return dataclasses.replace(files, model=_model_bytes(model))


def read_policy_files(directory: str, which: str = "final") -> LoadedFiles:
    """Read and verify the files of policy ``which`` of ``directory`` (no unpickling yet)."""
    if which not in POLICY_FILES:
        raise ConfigError(f"model {directory}: unknown policy {which!r}; allowed {sorted(POLICY_FILES)} (model:DIR or model:DIR@best)")
    if not os.path.isdir(directory):
        raise ConfigError(f"model {directory}: no such run directory")
    manifest = _read_manifest(directory)
    entry = manifest["policies"].get(which)
    model_name, vn_name = POLICY_FILES[which]
    if entry is None:
        if not os.path.exists(os.path.join(directory, MANIFEST)):
            raise ConfigError(
                f"model {directory}: no {MANIFEST}; only model directories written by raukf-gym train are loaded "
                "(loading unpickles code; see the README's note on saved models)"
            )
        raise ConfigError(f"model {directory}: no '{which}' policy in {MANIFEST}; it has {sorted(manifest['policies']) or 'none'}")
    data: dict[str, bytes] = {}
    for name, digest in entry.get("files", {}).items():
        path = os.path.join(directory, name)
        try:
            with open(path, "rb") as fh:
                blob = fh.read()
        except FileNotFoundError:
            raise ConfigError(f"model {directory}: {name} is missing (listed in {MANIFEST})") from None
        if sha256(blob) != digest:
            raise ConfigError(f"model {directory}: {name} does not match its SHA-256 in {MANIFEST} (truncated or changed since it was written)")
        data[name] = blob
    if model_name not in data:
        raise ConfigError(f"model {directory}: {MANIFEST} lists no {model_name}")
    if entry.get("normalized") and vn_name not in data:
        raise ConfigError(f"model {directory}: the policy was trained on normalised observations but {MANIFEST} lists no {vn_name}")
    algo = entry.get("algo", "ppo")
    if algo not in ALGOS:
        raise ConfigError(f"model {directory}: algo {algo!r} in {MANIFEST}; allowed {list(ALGOS)}")
    return LoadedFiles(directory, which, algo, data[model_name], data.get(vn_name))


def load_model(files: LoadedFiles, env: Any = None, **kwargs: Any):
    """The SB3 model from verified bytes."""
    cls = algo_class(files.algo)
    try:
        return cls.load(io.BytesIO(files.model), env=env, device="cpu", **kwargs)
    except Exception as exc:  # a corrupt zip, a wrong algorithm, an incompatible SB3 version
        raise ConfigError(f"model {files.directory}: {POLICY_FILES[files.which][0]} is not a loadable {files.algo.upper()} model ({type(exc).__name__}: {exc})") from None


def load_vecnormalize(files: LoadedFiles, venv: Any = None):
    """The VecNormalize statistics from verified bytes (None when the policy has none)."""
    if files.vecnormalize is None:
        return None
    try:
        vn = pickle.loads(files.vecnormalize)
    except Exception as exc:
        raise ConfigError(f"model {files.directory}: {POLICY_FILES[files.which][1]} is not a VecNormalize pickle ({type(exc).__name__}: {exc})") from None
    if not hasattr(vn, "obs_rms"):
        raise ConfigError(f"model {files.directory}: {POLICY_FILES[files.which][1]} holds a {type(vn).__name__}, not VecNormalize statistics")
    if venv is not None:
        vn.set_venv(venv)
    return vn


def checkpoint_dirs(checkpoints_dir: str) -> list[tuple[int, str]]:
    """Checkpoint directories ``(step, path)``, newest first (temporary leftovers skipped)."""
    out = []
    if os.path.isdir(checkpoints_dir):
        for name in os.listdir(checkpoints_dir):
            if name.startswith("step_") and name[5:].isdigit():
                out.append((int(name[5:]), os.path.join(checkpoints_dir, name)))
    return sorted(out, reverse=True)
