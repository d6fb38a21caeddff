"""Gymnasium environments over the batched ships.

``gymnasium.make_vec("acship/CyberShip2-v0", num_envs=B, vectorization_mode="vector_entry_point",
...)`` gives :class:`CyberShip2VectorEnv`, which steps all B ships in one batched torch call
(:class:`acship.rl.core.ShipBatch`): no per-ship Python loop, no subprocesses.
``gymnasium.make("acship/CyberShip2-v0", ...)`` gives :class:`CyberShip2Env`, the same vector
env with B = 1 underneath, so the two agree exactly.

Seeding (docs/RL.md): ``reset(seed=s)`` gives ship i the seed s + i (gymnasium's
SyncVectorEnv rule), and ship i's n-th episode since that reset draws the disturbance noise
of ``simulate`` with ``seed = s + i``, ``batch = 1``, ``episode = n``.  So ship i of the
vector env equals the single env reset with seed s + i, episode after episode.

Autoreset: ``AutoresetMode.NEXT_STEP`` (gymnasium's default): the step after a ship's
episode ended resets that ship, ignores its action and returns its first observation with
reward 0 and terminated = truncated = False.  ``SAME_STEP`` (used by the SB3 adapter) and
``DISABLED`` are available through ``autoreset_mode=``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .configs import resolve_config
from .core import ShipBatch
from .options import EnvOptions

SEED_LIMIT = 2 ** 31


def env_options(rl_table: dict, overrides: dict) -> EnvOptions:
    """The config's `[rl.env]` with the keyword arguments given to make() on top."""
    env = rl_table.get("env", {})
    if not isinstance(env, dict):
        raise ValueError(f"rl.env: expected a table, got {env!r}")
    env = dict(env)
    env.update({k: v for k, v in overrides.items() if v is not None})
    return EnvOptions.from_dict(env)


class CyberShip2VectorEnv(VectorEnv):
    """B ships (CyberShip II, or the config's vessel) tracking the case's path; see the module docstring and
    docs/RL.md.

    Observation: (B, obs_dim) float32; action: (B, action_dim) float32 in [-1, 1] (action_dim 3, or 2 on the
    Otter: its body force (X, N), acship.rl.vessels); reward: (B,) float64.
    info: ``eta``, ``nu`` (B, 3) the states behind the observations, ``U`` (B, 3) the applied
    input, and at an episode's end ``tracking`` (rmse_x, rmse_y, rmse_psi, rmse_pos, effort,
    return, length, diverged), each with its ``_key`` mask (gymnasium's vector convention).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, case: str | None = None, config=None, mode: str | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, render_mode: str | None = None,
                 **options):
        if render_mode is not None:
            raise ValueError(f"render_mode: {render_mode!r}; this environment does not render (allowed: None)")
        cfg, rl = resolve_config(case, config)
        self.cfg = cfg
        self.opts = env_options(rl, {"mode": mode, **options})
        self.num_envs = int(num_envs)
        self.core = ShipBatch(cfg, self.opts, self.num_envs)
        self.horizon = cfg.steps
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = None
        self.single_observation_space = gym.spaces.Box(-self.opts.obs_clip, self.opts.obs_clip,
                                                      (self.core.obs_dim,), np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (self.core.action_dim,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._pending = np.zeros(self.num_envs, dtype=bool)   # episode ended on the last step
        self._seeded = False

    # ------------------------------------------------------------ reset
    def _seeds_for(self, seed, mask):
        B = self.num_envs
        if seed is None:
            per = [None] * B
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            per = [int(seed) + i for i in range(B)]
        elif isinstance(seed, (list, tuple, np.ndarray)) and len(seed) == B:
            per = [None if s is None else int(s) for s in seed]
        else:
            raise ValueError(f"seed: expected None, an integer or a list of {B} integers, got {seed!r}")
        if any(s is not None and not 0 <= s < SEED_LIMIT for s in per):
            raise ValueError(f"seed: every ship's seed must lie in [0, 2**31), got {seed!r}")
        seeds, episodes = self.core.seeds.copy(), self.core.episodes.copy()
        fresh = None
        for i in np.nonzero(mask)[0]:
            if per[i] is not None:
                seeds[i], episodes[i] = per[i], 0
            elif self._seeded:
                episodes[i] += 1                 # the next episode of the ship's own seed
            else:                                # never seeded: random seeds, as gymnasium's envs
                if fresh is None:
                    fresh = int(self.np_random.integers(0, SEED_LIMIT - B))
                seeds[i], episodes[i] = fresh + i, 0
        return seeds, episodes

    def reset(self, *, seed=None, options: dict | None = None):
        """Reset every ship, or those in ``options["reset_mask"]`` (a (B,) bool array)."""
        super().reset(seed=int(seed) if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)
                      else None)
        mask = np.ones(self.num_envs, dtype=bool)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(f"options['reset_mask']: expected a ({self.num_envs},) bool array with a True")
        seeds, episodes = self._seeds_for(seed, mask)
        self.core.reset(mask, seeds, episodes)
        self._seeded = True
        obs = self.core.observe()
        self.core.accumulate(torch.from_numpy(mask).to(self.core.device))
        self._pending[mask] = False
        return self._np_obs(obs), self._state_info({})

    # ------------------------------------------------------------ step
    def step(self, actions):
        """(obs: (B, obs_dim), reward: (B,), terminated, truncated: (B,), info) after one control step with actions:
        (B, action_dim)."""
        B, n = self.num_envs, self.core.action_dim
        a = np.asarray(actions, dtype=np.float32)
        if a.shape != (B, n):
            raise ValueError(f"actions: expected shape ({B}, {n}), got {a.shape}")
        if self.autoreset_mode == AutoresetMode.DISABLED and self._pending.any():
            raise RuntimeError("step() on a ship whose episode has ended; reset it first "
                               "(reset(options={'reset_mask': ...}))")
        a = np.clip(a, -1.0, 1.0)
        at = torch.from_numpy(a).to(self.core.device, self.core.dtype)
        obs, reward, term, trunc, U = self.core.step(at)
        pending = self._pending.copy()
        reward = reward.cpu().numpy()
        term, trunc = term.cpu().numpy(), trunc.cpu().numpy()
        reward[pending], term[pending], trunc[pending] = 0.0, False, False
        done = term | trunc
        info = {"U": U.cpu().numpy().astype(np.float64), "_U": ~pending}
        if done.any():
            info["tracking"] = self.core.episode_stats(torch.from_numpy(term))
            info["_tracking"] = done.copy()
        reset_now = None
        if self.autoreset_mode == AutoresetMode.NEXT_STEP and pending.any():
            reset_now = pending
        elif self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            info["final_obs"], info["_final_obs"] = self._np_obs(obs), done.copy()
            reset_now = done
        if reset_now is not None:
            seeds, episodes = self._seeds_for(None, reset_now)
            self.core.reset(reset_now, seeds, episodes)
            obs = self.core.observe()
            self.core.accumulate(torch.from_numpy(reset_now).to(self.core.device))
        self._pending = done if self.autoreset_mode != AutoresetMode.SAME_STEP else np.zeros(B, dtype=bool)
        return self._np_obs(obs), reward, term, trunc, self._state_info(info)

    # ------------------------------------------------------------ helpers
    @staticmethod
    def _np_obs(obs: torch.Tensor) -> np.ndarray:
        return obs.to(torch.float32).cpu().numpy()

    def _state_info(self, info: dict) -> dict:
        ones = np.ones(self.num_envs, dtype=bool)
        info.update({"eta": self.core.eta.double().cpu().numpy(), "_eta": ones,
                     "nu": self.core.nu.double().cpu().numpy(), "_nu": ones.copy(),
                     "k": self.core.k.cpu().numpy(), "_k": ones.copy()})
        return info

    def close_extras(self, **kwargs) -> None:
        """Nothing to close (no rendering, no subprocesses)."""
        pass


def _unbatch(info: dict) -> dict:
    """Ship 0's entries of a vector info dict (masked-out entries dropped)."""
    out = {}
    for key, value in info.items():
        if key.startswith("_"):
            continue
        mask = info.get("_" + key)
        if mask is not None and not mask[0]:
            continue
        if isinstance(value, dict):
            out[key] = {k: v[0].item() if isinstance(v[0], np.generic) else v[0] for k, v in value.items()}
        else:
            v = value[0]
            out[key] = v.item() if isinstance(v, np.generic) else v
    return out


class CyberShip2Env(gym.Env):
    """One ship: :class:`CyberShip2VectorEnv` with num_envs = 1 underneath (autoreset off)."""

    metadata = {"render_modes": []}

    def __init__(self, case: str | None = None, config=None, mode: str | None = None,
                 render_mode: str | None = None, **options):
        self._vec = CyberShip2VectorEnv(1, case, config, mode, AutoresetMode.DISABLED, render_mode, **options)
        self.cfg, self.opts, self.horizon = self._vec.cfg, self._vec.opts, self._vec.horizon
        self.observation_space = self._vec.single_observation_space
        self.action_space = self._vec.single_action_space
        self.render_mode = None

    @property
    def core(self) -> ShipBatch:
        """The batch of one ship this env steps."""
        return self._vec.core

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """(obs: (obs_dim,), info) of a new episode."""
        super().reset(seed=seed)
        obs, info = self._vec.reset(seed=seed, options=options)
        return obs[0], _unbatch(info)

    def step(self, action):
        """(obs: (obs_dim,), reward, terminated, truncated, info) after one control step with action: (action_dim,)."""
        obs, r, term, trunc, info = self._vec.step(np.asarray(action, dtype=np.float32)[None])
        return obs[0], float(r[0]), bool(term[0]), bool(trunc[0]), _unbatch(info)
