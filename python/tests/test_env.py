"""The Gymnasium environment on the virtual brick, in process and over a pseudo-terminal."""

import gc
import json
import os
import subprocess
import time
import urllib.request

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import nxt_learn


def env(tmp_path, **kw):
    kw.setdefault("steps", 40)
    return nxt_learn.NxtEnv(run_dir=str(tmp_path / "run"), **kw)


@pytest.mark.parametrize("observation", ["state", "sensors"])
def test_check_env_passes_on_the_sim(tmp_path, observation):
    e = env(tmp_path, observation=observation)
    check_env(e, skip_render_check=True)
    e.close()


@pytest.mark.parametrize("observation", ["state", "sensors"])
def test_check_env_passes_over_a_virtual_brick_pty(tmp_path, pty_brick, observation):
    e = env(
        tmp_path,
        port=pty_brick.port,
        timeout=pty_brick.timeout,
        observation=observation,
        steps=4,
    )
    # Real time: the same seed and actions need not observe the same (gymnasium's checks
    # then skip comparing the episodes' observations, and only those).
    assert e.spec.nondeterministic is True
    check_env(e, skip_render_check=True)
    e.close()


# check_env on the wrapped env warns that it is wrapped: that is the point here.
@pytest.mark.filterwarnings("ignore:.*different from the unwrapped version")
def test_check_env_passes_through_gymnasium_make_over_a_virtual_brick_pty(
    tmp_path, pty_brick
):
    e = gym.make(
        "nxt_learn/Wander-v0",
        port=pty_brick.port,
        timeout=pty_brick.timeout,
        steps=4,
        run_dir=str(tmp_path / "run"),
    )
    assert e.spec.nondeterministic is True
    assert e.unwrapped.spec.kwargs["port"] == pty_brick.port
    check_env(e.unwrapped, skip_render_check=True)
    check_env(e, skip_render_check=True)
    e.close()


def test_on_the_sim_the_spec_is_deterministic_and_names_the_arguments(tmp_path):
    e = env(tmp_path, observation="sensors")
    assert e.spec.nondeterministic is False
    assert e.spec.kwargs["observation"] == "sensors"
    m = gym.make("nxt_learn/Wander-v0", steps=5, run_dir=str(tmp_path / "m"))
    assert m.spec.nondeterministic is False and m.unwrapped.spec.kwargs["steps"] == 5
    m.close()


def test_the_spaces_are_the_tasks(tmp_path):
    e = env(tmp_path, observation="sensors")
    assert e.action_space == gym.spaces.Discrete(4)
    assert set(e.observation_space.spaces) == {"bumpers", "sonar_cm", "tacho_delta", "battery_mv"}
    assert env(tmp_path).observation_space == gym.spaces.Discrete(4)


def test_a_run_writes_the_clis_run_directory_and_report_reads_it(tmp_path, nxt_learn_bin):
    e = env(tmp_path, steps=30)
    s, info = e.reset(seed=4)
    assert info["pose"] is not None
    for i in range(30):
        s, r, terminated, truncated, info = e.step(3)
        assert not terminated
        assert truncated == (i == 29)
        assert info["step"] == i
        assert info["period"] == pytest.approx(0.25)
        assert not info["overran"]
        assert info["gap"] is not None
        assert len(info["pose"]) == 3
    summary = info["summary"]
    assert summary["steps"] == 30 and summary["exit"]["reason"] == "completed"
    run = tmp_path / "run"
    for f in ("trace.jsonl", "steps.csv", "summary.json", "checkpoint.json"):
        assert (run / f).is_file(), f
    rows = (run / "steps.csv").read_text().splitlines()
    assert len(rows) == 31
    out = subprocess.run(
        [nxt_learn_bin, "report", str(run)], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    e.close()


# The bluetooth model's plan is pipelined: the steps still close before the next choice.
@pytest.mark.parametrize("link_model", [None, "bluetooth"])
def test_the_rewards_and_states_are_the_ones_the_run_records(tmp_path, link_model):
    e = env(tmp_path, steps=50, link_model=link_model)
    s, _ = e.reset(seed=2)
    states = [s]
    rng = np.random.default_rng(0)
    got = []
    truncated = False
    while not truncated:
        s, r, _, truncated, _ = e.step(int(rng.integers(4)))
        got.append(r)
        states.append(s)
    header, *rows = (tmp_path / "run" / "steps.csv").read_text().splitlines()
    cols = header.split(",")
    rows = [dict(zip(cols, row.split(","))) for row in rows]
    assert [float(row["reward"]) for row in rows] == got
    assert [int(row["state"]) for row in rows] == states[:-1]
    assert [int(row["next_state"]) for row in rows] == states[1:]
    trace = (tmp_path / "run" / "trace.jsonl").read_text()
    assert ("pipelined:" in trace) == (link_model == "bluetooth")


def test_a_reset_starts_a_new_world_and_the_same_seed_the_same_episode(tmp_path):
    e = env(tmp_path, steps=20)

    def poses(seed):
        _, info = e.reset(seed=seed)
        return [info["pose"]] + [e.step(a % 4)[4]["pose"] for a in range(20)]

    first, again, other = poses(7), poses(7), poses(8)
    assert first == again
    # Every episode starts from the world's start pose, wherever the last one left the robot.
    assert first[-1] != first[0]
    assert other[0] == first[0]
    # Each episode its own run directory.
    assert (tmp_path / "run").is_dir() and (tmp_path / "run-3").is_dir()
    e.close()


def test_a_live_edit_of_the_rewards_applies_at_the_boundary(tmp_path):
    src = (nxt_learn_config_dir() / "wander1.toml").read_text()
    cfg = tmp_path / "wander1.toml"
    cfg.write_text(src)
    e = env(tmp_path, steps=30, config=str(cfg))
    e.reset(seed=1)
    versions = []
    for i in range(30):
        if i == 10:
            cfg.write_text(src.replace("forward = 1.0 ", "forward = 10.0 "))
        _, r, _, _, info = e.step(3)
        versions.append(info["config_version"])
        if info["config_version"] == 2 and r > 0:
            assert r == 10.0
    assert versions[0] == 1 and versions[-1] == 2
    e.close()


def nxt_learn_config_dir():
    import pathlib

    return pathlib.Path(__file__).resolve().parents[2] / "configs"


def test_a_bad_task_raises_value_error_with_the_clis_message(tmp_path):
    with pytest.raises(ValueError, match="nosuchtask"):
        nxt_learn.NxtEnv(task="nosuchtask")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [")
    with pytest.raises(ValueError, match="bad.toml"):
        nxt_learn.NxtEnv(task=str(bad))


def test_a_reply_timeout_outside_the_clis_range_raises_value_error(tmp_path):
    e = env(tmp_path, timeout=0.001)
    with pytest.raises(ValueError, match="timeout 0.001 s: expected 0.01 to 60 seconds"):
        e.reset(seed=1)
    e.close()


def test_a_missing_port_raises_connection_error_with_the_hint(tmp_path):
    e = env(tmp_path, port="bt:/nonexistent/nxt")
    with pytest.raises(ConnectionError, match="/nonexistent/nxt"):
        e.reset()
    # Nothing was run: no run directory is left behind.
    assert not (tmp_path / "run").exists()


def test_garbage_collection_stops_and_saves_the_run(tmp_path):
    e = env(tmp_path, steps=100)
    e.reset(seed=1)
    for _ in range(5):
        e.step(3)
    del e
    gc.collect()
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["steps"] == 5
    assert summary["exit"]["reason"] == "stopped"


def test_a_sync_vector_env_runs_several_virtual_bricks(tmp_path):
    fns = [
        (lambda i=i: nxt_learn.NxtEnv(steps=20, run_dir=str(tmp_path / f"b{i}")))
        for i in range(3)
    ]
    v = gym.vector.SyncVectorEnv(fns)
    obs, _ = v.reset(seed=[1, 2, 3])
    assert obs.shape == (3,)
    for _ in range(10):
        obs, r, term, trunc, _ = v.step(np.array([3, 3, 3]))
        assert r.shape == (3,) and not term.any()
    v.close()
    for i in range(3):
        assert (tmp_path / f"b{i}" / "steps.csv").is_file()


def test_registered_for_gymnasium_make(tmp_path):
    e = gym.make("nxt_learn/Wander-v0", steps=5, run_dir=str(tmp_path / "run"))
    e.reset(seed=1)
    e.step(0)
    e.close()


def test_the_dashboard_serves_the_run(tmp_path):
    e = env(tmp_path, steps=10, dashboard="127.0.0.1:0")
    e.reset(seed=1)
    url = e.dashboard_url
    assert url.startswith("http://127.0.0.1:")
    with urllib.request.urlopen(url, timeout=5) as page:
        assert page.status == 200
    e.close()


CTRL_C_SCRIPT = """
import sys, nxt_learn
env = nxt_learn.NxtEnv(
    port=sys.argv[1], steps=1000, run_dir=sys.argv[2], timeout=float(sys.argv[3])
)
env.reset(seed=1)
print("stepping", flush=True)
try:
    while True:
        env.step(3)
except KeyboardInterrupt:
    print("interrupted", flush=True)
"""


def test_ctrl_c_in_a_step_stops_the_run_with_the_motors_off(tmp_path, pty_brick):
    import signal
    import sys

    run = tmp_path / "run"
    log = tmp_path / "stderr.txt"
    with open(log, "w") as err:
        p = subprocess.Popen(
            [
                sys.executable,
                "-c",
                CTRL_C_SCRIPT,
                pty_brick.port,
                str(run),
                str(pty_brick.timeout),
            ],
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
            # What the run was doing, should it not stop.
            env={**os.environ, "RUST_LOG": "info"},
        )
    try:
        assert p.stdout.readline().strip() == "stepping"
        # A few steps of real time, then Ctrl-C while step() waits for the boundary.
        import time

        steps = run / "steps.csv"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if steps.is_file() and len(steps.read_text().splitlines()) > 4:
                break
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        try:
            out, _ = p.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            tail = log.read_text()[-3000:]
            raise AssertionError(f"no exit 120 s after Ctrl-C; its log ends:\n{tail}")
    finally:
        # A run left behind would hold the pty and answer the next test's brick.
        if p.poll() is None:
            p.kill()
            p.wait()
    assert "interrupted" in out
    assert p.returncode == 0
    summary = json.loads((run / "summary.json").read_text())
    assert summary["exit"]["reason"] == "stopped"
    assert 4 <= summary["steps"] < 1000
    # The run's way out, as the trace records it.
    trace = (run / "trace.jsonl").read_text()
    assert "motors commanded off" in trace


def test_a_lost_link_raises_connection_error_with_the_hint_and_keeps_the_run(
    tmp_path, pty_brick, nxt_learn_bin
):
    e = env(tmp_path, port=pty_brick.port, timeout=pty_brick.timeout, steps=1000)
    e.reset(seed=1)
    for _ in range(3):
        e.step(0)
    pty_brick.close()
    # The loop tries to reconnect (three times, from 500 ms doubling), then gives up.
    with pytest.raises(ConnectionError, match="reconnect") as err:
        for _ in range(100):
            e.step(0)
    e.close()
    # The last attempt's reason carries what the CLI says about the port now.
    hint = cli_cannot_open_hint(nxt_learn_bin, pty_brick.port, tmp_path / "cli")
    assert hint in str(err.value)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["exit"]["reason"] == "link-lost"


def wait_until(cond, what, timeout=120.0):
    """Poll `cond` until it holds; generous, as a loaded machine is slow to start a run."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def csv_rows(path):
    return len(path.read_text().splitlines()) - 1 if path.is_file() else 0


def cannot_open_hint(message):
    """The part of a refusal to open a port that says why and what to do."""
    assert "cannot open" in message, message
    return message.split("cannot open", 1)[1].strip().splitlines()[0]


def cli_cannot_open_hint(nxt_learn_bin, port, run_dir):
    """A one-step CLI run on `port`, which it must fail to open: the hint it gives."""
    cli = subprocess.run(
        [nxt_learn_bin, "--task", "wander1", "--port", port, "--steps", "1",
         "--run-dir", str(run_dir)],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert cli.returncode != 0, cli.stderr
    return cannot_open_hint(cli.stderr)


def test_a_port_busy_with_a_cli_run_raises_connection_error_with_the_clis_hint(
    tmp_path, pty_brick, nxt_learn_bin
):
    cli_run = tmp_path / "cli"
    cli = subprocess.Popen(
        [nxt_learn_bin, "--task", "wander1", "--port", pty_brick.port, "--steps", "100000",
         "--run-dir", str(cli_run)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        # The CLI holds the port once it has closed a step on it.
        wait_until(lambda: csv_rows(cli_run / "steps.csv") >= 1 or cli.poll() is not None,
                   "the CLI run's first step")
        assert cli.poll() is None, "the CLI run ended before the test could use its port"
        # What the CLI itself says when the port is taken, as the reference for the hint.
        hint = cli_cannot_open_hint(nxt_learn_bin, pty_brick.port, tmp_path / "cli-2")
        assert "busy" in hint
        e = env(tmp_path, port=pty_brick.port, timeout=pty_brick.timeout)
        with pytest.raises(ConnectionError) as err:
            e.reset()
        assert hint in str(err.value)
        assert cli.poll() is None, "the refused env must leave the CLI's run going"
    finally:
        cli.kill()
        cli.wait()


def test_a_port_busy_with_another_env_raises_connection_error_with_the_hint(
    tmp_path, pty_brick
):
    first = env(tmp_path, port=pty_brick.port, timeout=pty_brick.timeout, steps=1000)
    first.reset(seed=1)
    first.step(0)
    second = nxt_learn.NxtEnv(
        port=pty_brick.port, timeout=pty_brick.timeout, run_dir=str(tmp_path / "second")
    )
    with pytest.raises(ConnectionError, match="close other programs using it"):
        second.reset()
    # The first env's run is untouched by the refusal.
    _, _, _, _, info = first.step(0)
    assert info["step"] == 1
    first.close()
