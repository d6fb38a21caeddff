"""stable-baselines3 over the batched ships: a native VecEnv, callbacks, model building.

:class:`ShipsVecEnv` is an SB3 ``VecEnv`` over one :class:`~acship.rl.env.CyberShip2VectorEnv`
in ``SAME_STEP`` autoreset (SB3's convention: a finished ship's ``terminal_observation`` and
``TimeLimit.truncated`` go in its info, the returned observation is already the next
episode's): all ships in one batched call, no subprocesses, no DummyVecEnv loop.  SB3's seeding
(``seed(s)``: env i gets s + i) is the environment's own rule (docs/RL.md).
:class:`MixedShipsVecEnv` puts several such envs (one per case) side by side as one VecEnv.
"""

from __future__ import annotations

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import TensorBoardOutputFormat
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from .env import CyberShip2VectorEnv

ALGORITHMS = {"ppo": PPO, "sac": SAC}
ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU, "gelu": nn.GELU}
TRACKING_TAGS = ("rmse_x", "rmse_y", "rmse_psi", "rmse_pos", "effort", "return", "length", "diverged")


class ShipsVecEnv(VecEnv):
    """SB3 VecEnv whose num_envs environments are the B ships of one batched vector env."""

    def __init__(self, venv: CyberShip2VectorEnv):
        if venv.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError("ShipsVecEnv needs a CyberShip2VectorEnv with autoreset_mode=SAME_STEP")
        self.venv = venv
        self.render_mode = None
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions = None

    @classmethod
    def make(cls, num_envs: int, case=None, config=None, **options) -> "ShipsVecEnv":
        """A vector env of ``num_envs`` ships on ``case`` or ``config``, SB3's same-step autoreset."""
        return cls(CyberShip2VectorEnv(num_envs, case, config, autoreset_mode=AutoresetMode.SAME_STEP,
                                       **options))

    def reset(self):
        """obs: (num_envs, obs_dim) of new episodes (the seeds set, used once)."""
        seed = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, _ = self.venv.reset(seed=seed)
        self._reset_seeds()          # seeds are used once, as DummyVecEnv uses them
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Hold actions: (num_envs, action_dim) for :meth:`step_wait`."""
        self._actions = actions

    def step_wait(self):
        """(obs, rewards, dones, infos) of the held actions, in SB3's VecEnv form (final observations in infos)."""
        obs, reward, term, trunc, info = self.venv.step(self._actions)
        dones = term | trunc
        infos = [{"TimeLimit.truncated": bool(trunc[i] and not term[i])} for i in range(self.num_envs)]
        if dones.any():
            final, stats = info["final_obs"], info["tracking"]
            for i in np.nonzero(dones)[0]:
                infos[i]["terminal_observation"] = final[i]
                infos[i]["tracking"] = {k: v[i].item() for k, v in stats.items()}
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        """Close the vector env."""
        self.venv.close()

    # one underlying environment serves every index
    def get_attr(self, attr_name, indices=None):
        """The vector env's attribute, once per index."""
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None) -> None:
        """Set the vector env's attribute (shared by every ship)."""
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        """Call the vector env's method once; its result once per index."""
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        """False per index: the ships are not gym wrappers."""
        return [False for _ in self._get_indices(indices)]


class MixedShipsVecEnv(VecEnv):
    """One SB3 VecEnv over several :class:`ShipsVecEnv` parts side by side (mixed-case training).

    Part p's ships are the indices [start_p, start_p + n_p) of the mixed env, in the order given
    (so with two parts of n/2 ships: ships 0..n/2-1 on the first, the rest on the second).  Each
    part is its own batched env (its own run config: case, TDC gains), stepped in one call; no
    subprocesses.  Seeding follows SB3's rule over the whole env: ``seed(s)`` gives mixed ship j the
    seed s + j, so mixed ship j equals ship j - start_p of part p's env seeded s + start_p, or ship j
    of a single-case env of the same size seeded s.  The parts must have the same observation and
    action spaces (one policy).
    """

    def __init__(self, parts: list[ShipsVecEnv]):
        if len(parts) < 2:
            raise ValueError("MixedShipsVecEnv needs two or more parts")
        first = parts[0]
        for p in parts[1:]:
            if p.observation_space != first.observation_space or p.action_space != first.action_space:
                raise ValueError("MixedShipsVecEnv: the parts' observation or action spaces differ")
        self.parts = list(parts)
        self.bounds = np.cumsum([0] + [p.num_envs for p in parts])
        self.render_mode = None
        super().__init__(int(self.bounds[-1]), first.observation_space, first.action_space)
        self._actions = None

    def _slices(self):
        return [slice(int(a), int(b)) for a, b in zip(self.bounds[:-1], self.bounds[1:])]

    def reset(self):
        """obs: (num_envs, obs_dim): every part reset with its slice of the seeds and options."""
        obs = []
        for p, sl in zip(self.parts, self._slices()):
            p._seeds, p._options = list(self._seeds[sl]), list(self._options[sl])
            obs.append(p.reset())
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return np.concatenate(obs)

    def step_async(self, actions: np.ndarray) -> None:
        """Hold actions: (num_envs, action_dim) for :meth:`step_wait`."""
        self._actions = actions

    def step_wait(self):
        """(obs, rewards, dones, infos) of every part, concatenated in order."""
        obs, rew, dones, infos = [], [], [], []
        for p, sl in zip(self.parts, self._slices()):
            o, r, d, i = p.step(self._actions[sl])
            obs.append(o), rew.append(r), dones.append(d), infos.extend(i)
        return np.concatenate(obs), np.concatenate(rew), np.concatenate(dones), infos

    def close(self) -> None:
        """Close every part."""
        for p in self.parts:
            p.close()

    def _owner(self, i: int) -> ShipsVecEnv:
        return self.parts[int(np.searchsorted(self.bounds, i, side="right")) - 1]

    def get_attr(self, attr_name, indices=None):
        """The attribute of the part that holds each index."""
        return [getattr(self._owner(i).venv, attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None) -> None:
        """Set the attribute on every part."""
        for p in self.parts:
            p.set_attr(attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        """Call the method of the part that holds each index; the results."""
        return [getattr(self._owner(i).venv, method_name)(*method_args, **method_kwargs)
                for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        """False per index: the ships are not gym wrappers."""
        return [False for _ in self._get_indices(indices)]


# --------------------------------------------------------------------------- callbacks
class TqdmCallback(BaseCallback):
    """A progress bar on stderr, quiet when stderr is not a terminal (SB3's progress_bar needs rich)."""

    def __init__(self, enabled: bool = True, desc: str = "train"):
        super().__init__()
        self.enabled, self.desc, self.bar = enabled, desc, None

    def _on_training_start(self) -> None:
        from ..logs import progress_bar

        total = self.locals["total_timesteps"] - self.model.num_timesteps
        self.bar = progress_bar(total=total, desc=self.desc, unit="step", enabled=self.enabled, leave=False)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


class TrackingCallback(BaseCallback):
    """acship's ``tracking/*`` tags per finished episode, beside SB3's own tags.

    Written straight to SB3's TensorBoard writer at the current timestep: the mean over the
    episodes that end on that step (a batch's ships end together, the horizon being fixed).
    Every finished episode is also kept in :attr:`rows` (written to episodes.csv by train).
    """

    def __init__(self, config_text: str = ""):
        super().__init__()
        self.config_text, self.rows, self.writer = config_text, [], None

    def _on_training_start(self) -> None:
        self.writer = next((f.writer for f in self.logger.output_formats
                            if isinstance(f, TensorBoardOutputFormat)), None)
        if self.writer is not None and self.config_text:   # hyperparameters as text (STYLE, after CleanRL)
            self.writer.add_text("config", "```toml\n" + self.config_text + "\n```", self.num_timesteps)

    def _on_step(self) -> bool:
        ended = [(i, info["tracking"]) for i, (info, done) in
                 enumerate(zip(self.locals["infos"], self.locals["dones"])) if done and "tracking" in info]
        if not ended:
            return True
        for i, stats in ended:
            self.rows.append({"timesteps": self.num_timesteps, "ship": i, **stats})
        if self.writer is not None:
            for tag in TRACKING_TAGS:
                vals = [float(s[tag]) for _, s in ended if tag in s]
                ok = [v for v in vals if np.isfinite(v)]
                if ok:
                    self.writer.add_scalar(f"tracking/{tag}", float(np.mean(ok)), self.num_timesteps)
        return True


# --------------------------------------------------------------------------- models
class LinearToZero:
    """x times the remaining progress (1 at the start, 0 at the end): the zoo's 'lin_<x>'.
    A class, not a closure, so a saved model's schedule loads by name (SB3 >= 2.3)."""

    def __init__(self, start: float):
        self.start = float(start)

    def __call__(self, progress_remaining: float) -> float:
        return self.start * progress_remaining

    def __repr__(self) -> str:
        return f"lin_{self.start!r}"


def schedule(value):
    """A number, or 'lin_<x>' (rl-baselines3-zoo's notation)."""
    if isinstance(value, str):
        return LinearToZero(float(value[4:]))
    return float(value)


def policy_kwargs(table: dict) -> dict:
    """SB3's policy_kwargs from the checked table (activation names as torch classes)."""
    out = dict(table)
    if "activation_fn" in out:
        out["activation_fn"] = ACTIVATIONS[out["activation_fn"]]
    return out


def model_kwargs(algo: str, hyper: dict) -> dict:
    """SB3 constructor arguments from a checked `[rl.<algo>]` table (rl.options)."""
    kw = {k: v for k, v in hyper.items() if k not in ("n_envs", "n_timesteps", "policy_kwargs")}
    kw["learning_rate"] = schedule(kw["learning_rate"])
    if algo == "ppo":
        kw["clip_range"] = schedule(kw["clip_range"])
    kw["policy_kwargs"] = policy_kwargs(hyper["policy_kwargs"])
    return kw


def build_model(algo: str, hyper: dict, env: VecEnv, seed: int, device: str, tensorboard_log: str | None):
    """A new SB3 ``algo`` model (MlpPolicy) on ``env`` with the hyperparameters ``hyper``."""
    return ALGORITHMS[algo]("MlpPolicy", env, seed=seed, device=device, tensorboard_log=tensorboard_log,
                            verbose=0, **model_kwargs(algo, hyper))


def load_model(algo: str, path: str, env: VecEnv, device: str, tensorboard_log: str | None):
    """An SB3 ``algo`` model loaded from ``path``, attached to ``env``."""
    return ALGORITHMS[algo].load(path, env=env, device=device, tensorboard_log=tensorboard_log)
