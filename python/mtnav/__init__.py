"""mtnav from Python: the guidewire + catheter navigation simulator as Gymnasium environments.

``gymnasium.make("mtnav/KclMt-v0", tracking="dual", reward="dense")`` gives one environment,
:class:`KclMtVectorEnv` N of them stepped in Rust threads, :func:`read_demos` the recorded
demonstrations as arrays. The Rust crate (``mtnav._mtnav``) does all the work; this module only
adapts its values to Gymnasium's types. Robertshaw, Karstensen, Jackson et al. (IJCARS 2024).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Iterator

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _mtnav

__all__ = ["KclMtEnv", "KclMtVectorEnv", "read_demo", "read_demos", "register_envs"]

ACT_DIM: int = _mtnav.ACT_DIM


def _default_dir(name: str) -> Path:
    """``$MTNAV_ROOT/<name>`` if set, else ``./<name>`` (run from a clone of the repository)."""
    return Path(os.environ.get("MTNAV_ROOT", ".")) / name


def _info(text: str) -> dict[str, Any]:
    info = json.loads(text)
    for key in ("guidewire_tip", "catheter_tip"):
        info[key] = np.asarray(info[key], dtype=np.float64)
    return info


def _spaces(obs_dim: int) -> tuple[spaces.Box, spaces.Box]:
    # The Rust env clamps every observation value to [-1, 1] (env::observation) and the
    # action too.
    obs = spaces.Box(-1.0, 1.0, shape=(obs_dim,), dtype=np.float32)
    act = spaces.Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float32)
    return obs, act


class KclMtEnv(gym.Env):
    """Navigate the guidewire tip to a target in the KCL mechanical-thrombectomy anatomy.

    Args:
        tracking: ``"single"`` (guidewire observed, 18 values) or ``"dual"`` (30 values).
        reward: ``"dense"`` (R1), ``"irl"`` (R2, the networks in ``models_dir``) or
            ``"shaped"`` (R3 = R1 + 0.001 R2).
        split: targets drawn at reset: ``"train"`` or held-out ``"test"``.
        seed: seed of the first reset when ``reset()`` is called without one.
        configs_dir: the directory of ``env.toml`` (default ``$MTNAV_ROOT/configs``).
        models_dir: the IRL reward networks (default ``$MTNAV_ROOT/models``).
        render_mode: ``None`` or ``"rgb_array"`` (the fluoroscopy view, H x W x 3 uint8).

    ``terminated`` = the guidewire tip reached the target (5 mm); ``truncated`` = 400 steps or
    a simulation failure (``info["sim_error"]``). The info carries the paper's metrics:
    ``success``, ``path_ratio``, ``procedure_time_s``, ``tip_force_n`` (N, this step), ``tip_force_mean_n``, ``max_contact_force_n`` and more.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 7.5}

    def __init__(
        self,
        tracking: str = "single",
        reward: str = "dense",
        split: str = "train",
        seed: int | None = None,
        configs_dir: str | os.PathLike | None = None,
        models_dir: str | os.PathLike | None = None,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (640, 480),
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r} is not supported (use 'rgb_array')")
        self._env = _mtnav.Env(
            str(configs_dir or _default_dir("configs")),
            str(models_dir or _default_dir("models")),
            tracking=tracking,
            reward=reward,
            split=split,
        )
        self.observation_space, self.action_space = _spaces(self._env.obs_dim)
        self.render_mode = render_mode
        self.render_size = render_size
        self.metadata = dict(self.metadata, render_fps=self._env.control_hz)
        self.spec_max_steps = self._env.max_steps
        self._first_seed = seed

    @property
    def obs_layout(self) -> str:
        """The index ranges of the observation vector."""
        return self._env.obs_layout

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed if seed is not None else self._first_seed)
        self._first_seed = None
        # The target (side, then one of the split's targets) is drawn in Rust from this seed.
        episode_seed = int(self.np_random.integers(0, 2**63 - 1)) if seed is None else seed
        obs, info = self._env.reset(int(episode_seed))
        return np.asarray(obs, dtype=np.float32), _info(info)

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        obs, reward, terminated, truncated, info = self._env.step(a.tolist())
        return np.asarray(obs, dtype=np.float32), float(reward), terminated, truncated, _info(info)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        w, h = self.render_size
        return np.frombuffer(self._env.render(w, h), dtype=np.uint8).reshape(h, w, 3)


class KclMtVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` :class:`KclMtEnv` stepped together in Rust threads with the GIL released.

    Same keyword arguments as :class:`KclMtEnv` plus ``threads`` (0 = one per core). Autoreset
    is Gymnasium's next-step mode: the step after an episode ended returns that environment's
    reset observation with reward 0 (its action is ignored). ``reset(seed=s)`` seeds env ``i``
    with ``s + i``; its later episodes continue with ``+ num_envs`` each. ``infos`` is
    Gymnasium's dict of arrays with ``_key`` masks.
    """

    # Gymnasium 1.0 (the newest that Stable-Baselines3 2.4, the last SB3 for torch < 2.3, accepts)
    # has next-step autoreset only and no AutoresetMode; 1.1+ asks vector envs to name it.
    metadata = (
        {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP} if hasattr(gym.vector, "AutoresetMode") else {}
    )

    def __init__(
        self,
        num_envs: int,
        tracking: str = "single",
        reward: str = "dense",
        split: str = "train",
        seed: int | None = None,
        configs_dir: str | os.PathLike | None = None,
        models_dir: str | os.PathLike | None = None,
        threads: int = 0,
    ):
        self._env = _mtnav.VecEnv(
            num_envs,
            str(configs_dir or _default_dir("configs")),
            str(models_dir or _default_dir("models")),
            tracking=tracking,
            reward=reward,
            split=split,
            threads=threads,
        )
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = _spaces(self._env.obs_dim)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self._first_seed = seed
        self._rng = np.random.default_rng(seed)

    @property
    def threads(self) -> int:
        return self._env.threads

    def _obs(self, flat) -> np.ndarray:
        return np.asarray(flat, dtype=np.float32).reshape(self.num_envs, -1)

    def _infos(self, texts: list[str]) -> dict[str, Any]:
        infos: dict[str, Any] = {}
        for i, text in enumerate(texts):
            infos = self._add_info(infos, _info(text), i)
        return infos

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if isinstance(seed, (list, tuple)):
            seed = seed[0]
        if seed is None:
            seed = self._first_seed if self._first_seed is not None else int(self._rng.integers(0, 2**62))
        self._first_seed = None
        obs, infos = self._env.reset(int(seed))
        return self._obs(obs), self._infos(infos)

    def step(self, actions):
        a = np.asarray(actions, dtype=np.float64).reshape(-1)
        obs, rewards, terminated, truncated, infos = self._env.step(a.tolist())
        return (
            self._obs(obs),
            np.asarray(rewards, dtype=np.float64),
            np.asarray(terminated, dtype=np.bool_),
            np.asarray(truncated, dtype=np.bool_),
            self._infos(infos),
        )


def read_demo(path: str | os.PathLike) -> dict[str, Any]:
    """One ``demos/*.mcap`` demonstration (read by the crate's MCAP reader) as arrays:
    ``obs`` and ``next_obs`` (steps x dim float32, as the policy saw them), ``acts`` (steps x 4,
    the continuous action sent to the env), ``rews``, ``terminated``, ``truncated``, and
    ``meta`` / ``summary`` (the recording's metadata). Raises ``ValueError`` naming the file
    and the cause for a file that is not a valid demonstration."""
    obs, next_obs, acts, rews, term, trunc, dim, meta = _mtnav.read_demo(str(path))
    n = len(rews)
    m = json.loads(meta)
    return {
        "obs": np.asarray(obs, dtype=np.float32).reshape(n, dim),
        "next_obs": np.asarray(next_obs, dtype=np.float32).reshape(n, dim),
        "acts": np.asarray(acts, dtype=np.float64).reshape(n, ACT_DIM),
        "rews": np.asarray(rews, dtype=np.float64),
        "terminated": np.asarray(term, dtype=np.bool_),
        "truncated": np.asarray(trunc, dtype=np.bool_),
        "meta": m["meta"],
        "summary": m["summary"],
        "path": m["path"],
    }


def read_demos(directory: str | os.PathLike | None = None) -> Iterator[dict[str, Any]]:
    """Every ``*.mcap`` in ``directory`` (default ``$MTNAV_ROOT/demos``), in name order, as
    :func:`read_demo` dicts."""
    d = Path(directory) if directory is not None else _default_dir("demos")
    files = sorted(d.glob("*.mcap"))
    if not files:
        raise ValueError(f"{d}: no *.mcap demonstrations")
    for f in files:
        yield read_demo(f)


def register_envs() -> None:
    """Registers ``mtnav/KclMt-v0`` (Gymnasium entry point; also run on import)."""
    if "mtnav/KclMt-v0" not in gym.registry:
        gym.register(
            id="mtnav/KclMt-v0",
            entry_point="mtnav:KclMtEnv",
            vector_entry_point="mtnav:KclMtVectorEnv",
        )


register_envs()
