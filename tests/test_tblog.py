"""TensorBoard logger: events read back with
tensorboard's own reader (which checks every record's CRC-32C with its own code)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from tensorboard.backend.event_processing import event_accumulator as ea
from tensorboard.plugins.hparams import plugin_data_pb2

from acship.config import ConfigError, load_config
from acship.logging.tblog import EpisodeLogger, RunLogger

B, STEPS, SHIP = 3, 20, 1  # sim.duration = 0.4 s at dt = 0.02 s (D6) -> T = 20


def make_cfg(configs_dir, *extra):
    sets = ["sim.duration=0.4", f"log.ship={SHIP}", "log.tensorboard=true", *extra]
    return load_config(configs_dir / "case1_tdc.toml", sets, batch=B)


def synthetic_info(gen, ac: bool):
    r = lambda *s: torch.randn(*s, generator=gen, dtype=torch.float64)  # noqa: E731
    info = {"u_tdc": r(B, 3)}
    if ac:
        info.update(u_ac=r(B, 3), J=r(B), e_c=r(B), e_a=r(B), rho_c=r(B).abs(), rho_a=r(B).abs(),
                    n_critic_steps=torch.randint(0, 101, (B,), generator=gen),  # integer tensors (D26)
                    n_actor_steps=torch.randint(0, 71, (B,), generator=gen),
                    weights={"W_a2": r(B, 10, 3), "W_c2": r(B, 12, 1)})
    return info


def drive(logger, ac: bool, seed=0):
    """Feed STEPS synthetic steps; returns what was fed, per step."""
    gen = torch.Generator().manual_seed(seed)
    fed = []
    for k in range(STEPS):
        e = torch.randn(B, 3, generator=gen, dtype=torch.float64)
        U = torch.randn(B, 3, generator=gen, dtype=torch.float64)
        info = synthetic_info(gen, ac)
        logger.step(k, e, U, info)
        fed.append((e, U, info))
    return fed


def fake_result():
    agg = {"rmse_x_all": 0.125, "rmse_y_all": 0.25, "rmse_psi_all": 0.0625, "rmse_x_after": 0.03125,
           "rmse_y_after": 0.5, "rmse_psi_after": 0.75, "effort_all": 12.5, "iae_x_all": 9.0}
    return SimpleNamespace(aggregate={k: {"mean": v, "std": 1.0} for k, v in agg.items()},
                           diverged=[{"ship": 2, "step": 7}])


def read(logdir):
    acc = ea.EventAccumulator(str(logdir), size_guidance={k: 0 for k in ea.DEFAULT_SIZE_GUIDANCE})
    acc.Reload()
    return acc


def f32(x) -> float:
    """What a TensorBoard scalar (simple_value, float32) holds for x."""
    return float(np.float32(float(x)))


def series(acc, tag):
    return {ev.step: ev.value for ev in acc.Scalars(tag)}


def test_run_logger_actdc_tags_values_histograms_hparams(tmp_path, configs_dir):
    cfg = make_cfg(configs_dir, 'controller.kind="actdc"')
    assert cfg.steps == STEPS
    log = RunLogger(tmp_path, cfg, hist_every=5)
    fed = drive(log, ac=True)
    log.close()
    log.final(fake_result())  # after close: a second event file in the same run
    assert len(list(tmp_path.glob("events.out.tfevents.*"))) == 2

    acc = read(tmp_path)
    tags = set(acc.Tags()["scalars"])
    expected = {f"tracking/e_{a}" for a in ("x", "y", "psi")}
    expected |= {f"control/{p}_{a}" for p in ("U", "u_tdc", "u_ac") for a in ("x", "y", "psi")}
    expected |= {f"learner/{n}" for n in ("J", "e_c", "e_a", "n_critic_steps", "n_actor_steps",
                                          "rho_c", "rho_a")}
    expected |= {f"weights/W_a2/{j}_{k}" for j in range(10) for k in range(3)}
    expected |= {f"weights/W_c2/{j}_0" for j in range(12)}
    final = {f"final/{n}" for n in ("rmse_x_all", "rmse_y_all", "rmse_psi_all", "rmse_x_after",
                                    "rmse_y_after", "rmse_psi_after", "effort_all", "n_diverged")}
    assert tags == expected | final

    # every per-step tag at every step, holding the selected ship's input (not ship 0's)
    for k, (e, U, info) in enumerate(fed):
        s = SHIP
        want = {"tracking/e_psi": e[s, 2], "control/U_y": U[s, 1], "control/u_tdc_x": info["u_tdc"][s, 0],
                "control/u_ac_psi": info["u_ac"][s, 2], "learner/J": info["J"][s],
                "learner/e_c": info["e_c"][s], "learner/e_a": info["e_a"][s],
                "learner/rho_c": info["rho_c"][s], "learner/rho_a": info["rho_a"][s],
                "learner/n_critic_steps": info["n_critic_steps"][s],
                "learner/n_actor_steps": info["n_actor_steps"][s],
                "weights/W_a2/7_2": info["weights"]["W_a2"][s, 7, 2],
                "weights/W_a2/0_1": info["weights"]["W_a2"][s, 0, 1],
                "weights/W_c2/11_0": info["weights"]["W_c2"][s, 11, 0]}
        for tag, x in want.items():
            assert series(acc, tag)[k] == f32(x), (tag, k)
        assert series(acc, "tracking/e_psi")[k] != f32(e[0, 2])
    for tag in expected:
        assert sorted(series(acc, tag)) == list(range(STEPS)), tag

    # histograms over all ships, every 5 steps and at the last step
    assert set(acc.Tags()["histograms"]) == {"weights_hist/W_a2", "weights_hist/W_c2"}
    hist = acc.Histograms("weights_hist/W_a2")
    assert [h.step for h in hist] == [0, 5, 10, 15, 19]
    for h in hist:
        w = fed[h.step][2]["weights"]["W_a2"].numpy()
        hv = h.histogram_value
        assert hv.num == B * 10 * 3
        assert hv.min == w.min() and hv.max == w.max()
        assert hv.sum == pytest.approx(w.sum(), rel=1e-12, abs=1e-12)
        assert sum(hv.bucket) == B * 10 * 3
    assert acc.Histograms("weights_hist/W_c2")[2].histogram_value.num == B * 12

    # final metrics at step T and the hparams (experiment + session start with the config)
    assert series(acc, "final/rmse_x_all") == {STEPS: 0.125}
    assert series(acc, "final/effort_all") == {STEPS: 12.5}
    assert series(acc, "final/n_diverged") == {STEPS: 1.0}
    content = acc.PluginTagToContent("hparams")
    start = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/session_start_info"])
    hp = start.session_start_info.hparams
    assert hp["controller.kind"].string_value == "actdc"
    assert hp["controller.kp_x"].number_value == 2.0  # D12
    assert hp["controller.learner.zeta"].number_value == 0.92  # D23
    assert hp["controller.learner.n_c"].number_value == 100  # D26
    assert hp["controller.learner.rule"].string_value == "paper"
    assert hp["controller.learner.bias"].string_value == "false"
    assert hp["controller.learner.actor_hidden"].string_value == "[10]"
    assert hp["batch"].number_value == B
    exp = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/experiment"]).experiment
    assert {m.name.tag for m in exp.metric_infos} == final
    assert "run/config/text_summary" in acc.Tags()["tensors"]  # torch names add_text tags so


def test_run_logger_tdc_only_and_every(tmp_path, configs_dir):
    cfg = make_cfg(configs_dir, "log.every=3")
    log = RunLogger(tmp_path, cfg, hist_every=5)
    fed = drive(log, ac=False)
    log.final(fake_result())  # before close works too
    log.close()
    acc = read(tmp_path)
    tags = set(acc.Tags()["scalars"])
    per_step = {t for t in tags if not t.startswith("final/")}
    assert per_step == {f"{p}_{a}" for p in ("tracking/e", "control/U", "control/u_tdc")
                        for a in ("x", "y", "psi")}
    assert acc.Tags()["histograms"] == []
    assert sorted(series(acc, "control/u_tdc_y")) == [0, 3, 6, 9, 12, 15, 18]
    assert series(acc, "control/u_tdc_y")[9] == f32(fed[9][2]["u_tdc"][SHIP, 1])
    hp = plugin_data_pb2.HParamsPluginData.FromString(
        acc.PluginTagToContent("hparams")["_hparams_/session_start_info"]).session_start_info.hparams
    assert hp["controller.kind"].string_value == "tdc"
    assert series(acc, "final/rmse_psi_after") == {STEPS: 0.75}


def test_run_logger_in_a_real_actdc_run(tmp_path, configs_dir):
    """Through the runner and the AC-TDC controller: the logged values equal the run's
    own recorded arrays (trajectory, J, the output weights over time)."""
    from acship.engine.runner import simulate

    sets = ["sim.duration=0.4", f"log.ship={SHIP}", "controller.learner.n_c=5", "controller.learner.n_a=5"]
    cfg = load_config(configs_dir / "case1_actdc.toml", sets, batch=B)
    log = RunLogger(tmp_path, cfg, hist_every=10)
    try:
        res = simulate(cfg, log=log)
    finally:
        log.close()
    log.final(res)
    acc = read(tmp_path)
    a = res.arrays
    err = a["eta_d"][:STEPS, SHIP] - a["eta"][:STEPS, SHIP]
    err[:, 2] = np.angle(np.exp(1j * err[:, 2]))  # yaw wrapped to (-pi, pi] (D31)
    close = dict(rel=1e-6, abs=1e-7)  # float32 scalars
    for i, ax in enumerate(("x", "y", "psi")):
        got = series(acc, f"tracking/e_{ax}")
        assert [got[k] for k in range(STEPS)] == pytest.approx(err[:, i], **close)
        for tag, arr in ((f"control/U_{ax}", a["U"]), (f"control/u_ac_{ax}", a["u_ac"])):
            got = series(acc, tag)
            assert [got[k] for k in range(STEPS)] == pytest.approx(arr[:, SHIP, i], **close)
    for name in ("J", "e_c", "n_critic_steps", "rho_a"):
        got = series(acc, f"learner/{name}")
        assert [got[k] for k in range(STEPS)] == pytest.approx(a[name][:, SHIP], **close)
    r = list(a["weights_ships"]).index(SHIP)
    for tag, (j, c) in (("W_a2/4_1", (4, 1)), ("W_a2/9_2", (9, 2))):
        got = series(acc, f"weights/{tag}")
        assert [got[k] for k in range(STEPS)] == pytest.approx(a["W_a2_t"][:, r, j, c], **close)
    got = series(acc, "weights/W_c2/3_0")
    assert [got[k] for k in range(STEPS)] == pytest.approx(a["W_c2_t"][:, r, 3, 0], **close)
    assert [h.step for h in acc.Histograms("weights_hist/W_c2")] == [0, 10, 19]
    want = res.aggregate["rmse_x_all"]["mean"]
    assert series(acc, "final/rmse_x_all")[STEPS] == pytest.approx(want, rel=1e-6)


def test_log_ship_out_of_range(tmp_path, configs_dir):
    cfg = load_config(configs_dir / "case1_tdc.toml", ["log.ship=3"], batch=3)
    with pytest.raises(ConfigError, match=r"log\.ship.*0 \.\. 2"):
        RunLogger(tmp_path, cfg)


def test_episode_logger(tmp_path):
    log = EpisodeLogger(tmp_path)
    log.episode(0, {"rmse_x_all": {"mean": 0.5, "std": 0.1}, "n_diverged": 2,
                    "per_ship": np.array([1.0, math.nan, 3.0])})
    log.episode(1, {"rmse_x_all": {"mean": 0.25}, "n_diverged": 0, "per_ship": torch.tensor([4.0, 6.0])})
    with pytest.raises(TypeError, match="'note'"):
        log.episode(2, {"note": "text"})
    log.close()
    acc = read(tmp_path)
    assert series(acc, "episode/rmse_x_all") == {0: 0.5, 1: 0.25}
    assert series(acc, "episode/n_diverged") == {0: 2.0, 1: 0.0}
    assert series(acc, "episode/per_ship") == {0: 2.0, 1: 5.0}  # mean of the finite values


def test_close_writer_finishes_the_close_before_a_ctrl_c_is_raised():
    """A Ctrl-C during close() (tensorboard's flush and thread join) is held until the close has
    finished, then raised: the sweep's interrupt path removes the temporary event folder next,
    and a half-closed writer's thread would then write into a removed folder (a traceback)."""
    import os
    import signal
    import time

    import pytest

    from acship.logging.tblog import close_writer

    class Writer:
        finished = False

        def close(self):
            os.kill(os.getpid(), signal.SIGINT)   # Ctrl-C in the middle of the close
            time.sleep(0.05)
            for _ in range(1000):                 # bytecode for the interpreter to run a handler on
                pass
            self.finished = True

    before = signal.signal(signal.SIGINT, signal.default_int_handler)   # as at a terminal, whoever started pytest
    w = Writer()
    with pytest.raises(KeyboardInterrupt):
        close_writer(w)
    assert w.finished
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler   # restored
    signal.signal(signal.SIGINT, before)
    w2 = Writer.__new__(Writer)
    w2.close = lambda: setattr(w2, "finished", True)
    close_writer(w2)                              # no signal: no KeyboardInterrupt
    assert w2.finished


def test_sigint_deferred_holds_a_ctrl_c_to_the_end_of_the_block_and_nests():
    import os
    import signal

    import pytest

    from acship.io.atomic import sigint_deferred

    before = signal.signal(signal.SIGINT, signal.default_int_handler)   # as at a terminal
    done = []
    with pytest.raises(KeyboardInterrupt):
        with sigint_deferred():
            with sigint_deferred():               # nested: joins the outer block
                os.kill(os.getpid(), signal.SIGINT)
                for _ in range(1000):
                    pass
                done.append("inner")
            for _ in range(1000):
                pass
            done.append("outer")                  # still runs: the interrupt waits for the block
    assert done == ["inner", "outer"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    signal.signal(signal.SIGINT, before)
