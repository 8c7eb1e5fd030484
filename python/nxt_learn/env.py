"""The Gymnasium environment over nxt-learn's run loop (the Rust core is ``nxt_learn._core``).

Each episode is one run of the loop, as ``nxt-learn learn`` would make it, writing its own
run directory; ``reset()`` ends the run going (motors off, outputs saved) and starts the next.
"""

import dataclasses
import logging
import os
import sys

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from . import _core

_core.init_logging()
_log = logging.getLogger("nxt_learn")


class NxtEnv(gym.Env):
    """A robot (or the virtual brick) learning a task of nxt-learn's, one 250 ms step at a time.

    - ``task``: a task name (``wander1``) or a task file's path; ``config`` a task file
      to load and watch for live edits, as ``--config`` does.
    - ``port``: ``sim`` (the virtual brick, on virtual time), ``sim:WORLD``, ``usb``,
      ``bt:PATH`` (a Bluetooth serial port, or a ``nxt-learn virtual-brick --pty`` slave).
    - ``link_model``: what a sim link imitates (``none``, ``usb``, ``bluetooth``,
      ``bluetooth+40ms``), as ``--link-model``.
    - ``steps``: the episode's length (``truncated`` then).
    - ``run_dir``: the first episode's run directory (later ones: ``RUN_DIR-2``, ...);
      ``None``: ``runs/<time>-<task>`` as the CLI names them.
    - ``observation``: ``"state"`` (the task's state, ``Discrete``) or ``"sensors"``
      (bumpers, sonar cm, the wheels' tacho change over the step, battery mV).
    - ``seed``: the runs' seed (the sim's world, the loop's own learner); ``reset(seed=)``
      overrides it.
    - ``dashboard``: an address (``"127.0.0.1:0"``) to serve the live dashboard on; its
      URL goes to the log and to ``env.dashboard_url``.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        task="wander1",
        port="sim",
        link_model=None,
        steps=2000,
        run_dir=None,
        observation="state",
        seed=None,
        dashboard=None,
        config=None,
        pipeline=None,
        timeout=None,
    ):
        if observation not in ("state", "sensors"):
            raise ValueError(
                f"observation {observation!r}: expected 'state' or 'sensors'"
            )
        info = _core.task_info(task, None if config is None else os.fspath(config))
        # The library's answer, not the port's name: on a virtual clock a seeded episode
        # repeats exactly; in real time (a robot, a virtual brick behind a serial port) it
        # cannot (see `spec`).
        self.real_time = not _core.runs_on_virtual_time(port)
        # Built for direct construction; gymnasium.make replaces it with its own.
        self._spec = EnvSpec(
            id="nxt_learn/Wander-v0",
            entry_point="nxt_learn.env:NxtEnv",
            kwargs=dict(
                task=task,
                port=port,
                link_model=link_model,
                steps=steps,
                run_dir=run_dir,
                observation=observation,
                seed=seed,
                dashboard=dashboard,
                config=config,
                pipeline=pipeline,
                timeout=timeout,
            ),
        )
        self.task = task
        self.task_info = info
        self.port = port
        self.link_model = link_model
        self.steps = int(steps)
        if self.steps < 1:
            raise ValueError("steps must be at least 1")
        self.run_dir = None if run_dir is None else os.fspath(run_dir)
        self.observation = observation
        self.dashboard = dashboard
        self.config = None if config is None else os.fspath(config)
        self.pipeline = pipeline
        self.timeout = None if timeout is None else float(timeout)
        self._seed = seed
        self._run = None
        self._episode = 0
        self._step = None
        self._last_choice = None
        self.summaries = []
        self.action_space = spaces.Discrete(info["n_actions"])
        if observation == "state":
            self.observation_space = spaces.Discrete(info["n_states"])
        else:
            self.observation_space = spaces.Dict(
                {
                    "bumpers": spaces.MultiBinary(2),
                    "sonar_cm": spaces.Box(0, 255, shape=(1,), dtype=np.int32),
                    # One step's wheel travel, degrees; the tacho counters are 32-bit.
                    "tacho_delta": spaces.Box(
                        -(2**31), 2**31 - 1, shape=(2,), dtype=np.int64
                    ),
                    "battery_mv": spaces.Box(0, 65535, shape=(1,), dtype=np.int32),
                }
            )

    # ---- gymnasium API ----

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._stop()
        if seed is not None:
            run_seed = int(seed)
        elif self._episode == 0 and self._seed is not None:
            run_seed = int(self._seed)
        else:
            run_seed = int(self.np_random.integers(0, 2**63))
        self._episode += 1
        self._run = _core.Run(
            self.task,
            self.port,
            self.steps,
            run_seed,
            run_dir=self._episode_dir(),
            link_model=self.link_model,
            config=self.config,
            dashboard=self.dashboard,
            pipeline=self.pipeline,
            timeout=self.timeout,
        )
        if self._run.dashboard_url is not None:
            # As the CLI prints it: the URL to open (the token in it lets the buttons work).
            print(f"dashboard: {self._run.dashboard_url}", file=sys.stderr)
            _log.info("dashboard: %s", self._run.dashboard_url)
        choice = self._run.first()
        self._last_choice = choice
        self._battery = choice.get("battery_mv")
        obs = self._obs(choice, (0, 0))
        info = {"step": choice["step"], "run_dir": os.fspath(self._run.run_dir)}
        if choice.get("pose") is not None:
            info["pose"] = choice["pose"]
        return obs, info

    def step(self, action):
        if self._run is None:
            raise RuntimeError("call reset() before step()")
        a = int(action)
        if not self.action_space.contains(a):
            raise ValueError(
                f"action {action!r} is not one of the task's {self.action_space.n} actions"
            )
        try:
            step, choice = self._run.step(a)
        except KeyboardInterrupt:
            self._stop()
            raise
        if step.get("battery_mv") is not None:
            self._battery = step["battery_mv"]
        truncated = choice is None
        src = step if truncated else choice
        obs = self._obs(src, step["tacho_delta"])
        info = {
            "step": step["step"],
            "gap": step["gap"],
            "period": step["period"],
            "overran": step["overran"],
            "config_version": step["config_version"],
        }
        if step.get("pose") is not None:
            info["pose"] = step["pose"]
        if truncated:
            info["summary"] = self._stop()
        return obs, float(step["reward"]), False, truncated, info

    def close(self):
        self._stop()

    def __del__(self):
        try:
            self._stop()
        except Exception:
            pass

    # ---- helpers ----

    @property
    def spec(self):
        """The environment's ``EnvSpec``: ``gymnasium.make``'s, or one for these arguments.

        On a real-time link it says ``nondeterministic=True``: the robot's world does not
        reset with the seed (a reset leaves the robot where the last episode left it), and
        what a step observes depends on when, in wall-clock time, the sensors were read. So
        the same seed and actions need not give the same observations, and Gymnasium's
        checks skip comparing them. On a virtual clock every check applies.
        """
        spec = getattr(self, "_spec", None)
        if spec is not None and getattr(self, "real_time", False):
            return dataclasses.replace(spec, nondeterministic=True)
        return spec

    @spec.setter
    def spec(self, spec):
        self._spec = spec

    @property
    def dashboard_url(self):
        """The live dashboard's URL (with its token) while a run is going, else None."""
        return None if self._run is None else self._run.dashboard_url

    @property
    def current_run_dir(self):
        """The run directory of the episode going, or of the last one."""
        return self._last_dir

    _last_dir = None

    def _episode_dir(self):
        if self.run_dir is None:
            d = None
        elif self._episode == 1:
            d = self.run_dir
        else:
            d = f"{self.run_dir}-{self._episode}"
        self._last_dir = d
        return d

    def _stop(self):
        run, self._run = self._run, None
        if run is None:
            return None
        self._last_dir = os.fspath(run.run_dir)
        summary = run.close()
        if summary is not None:
            self.summaries.append(summary)
        return summary

    def _obs(self, src, tacho_delta):
        if self.observation == "state":
            # A closed step's s′, or the state a choice is made from.
            return int(src.get("next_state", src["state"]))
        bumpers = src.get("bumpers", (False, False))
        return {
            "bumpers": np.array([int(bumpers[0]), int(bumpers[1])], dtype=np.int8),
            "sonar_cm": np.array([src.get("sonar_cm", 255)], dtype=np.int32),
            "tacho_delta": np.array(tacho_delta, dtype=np.int64),
            "battery_mv": np.array([self._battery or 0], dtype=np.int32),
        }
