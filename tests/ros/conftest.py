"""ROS 2 test fixtures: a colcon build of ropedreamer_ros and node processes started from its
install tree (what ``ros2 run`` runs), on loopback, each test in a DDS domain of its own.

Why a domain per test: a node ended with ``kill -9`` leaves its participant in the other
processes' graph until its discovery lease runs out (seconds), so a later test in the same
domain would count the dead node's subscriptions as live ones and start publishing before its
own nodes had matched. The domain id is held by an ``flock`` on a file in the temporary
directory for the test's duration, so suites that run side by side on one machine (two clones,
CI beside a developer's run) never share one either."""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DOMAINS = range(30, 230)
"""DDS domain ids the tests take (Fast DDS's UDP ports allow 0-232; 0-29 are left to people)."""


def _lock_free_domain(start: int) -> tuple[int, object]:
    """Hold the first domain id from ``start`` (wrapping in :data:`DOMAINS`) no other test holds."""
    for offset in range(len(DOMAINS)):
        domain = DOMAINS[(start + offset) % len(DOMAINS)]
        handle = open(Path(tempfile.gettempdir()) / f"ropedreamer-ros-domain-{domain}.lock", "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        return domain, handle
    raise RuntimeError(f"every test domain {DOMAINS.start}-{DOMAINS.stop - 1} is in use")


_tests_started = 0
NODE_NAMES = {"sim": "rope_sim", "predictor": "rope_predictor", "recorder": "rope_recorder", "planner": "rope_planner"}


@pytest.fixture(autouse=True)
def ros_environment():
    """Every ROS participant of the test (this process and the nodes) stays on loopback, in a
    domain of the test's own (see the module docstring)."""
    global _tests_started
    saved = {k: os.environ.get(k) for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")}
    domain, lock = _lock_free_domain(os.getpid() * 7 + _tests_started)
    _tests_started += 1
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    yield
    lock.close()  # releases the flock
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


def pytest_collection_modifyitems(items):
    """Every test under tests/ros is marked ``ros``."""
    here = Path(__file__).parent
    for item in items:
        if here in Path(item.fspath).parents:
            item.add_marker(pytest.mark.ros)


@pytest.fixture(scope="session")
def ros_install(tmp_path_factory) -> Path:
    """``colcon build`` of ros2_ws into a temporary base; returns its install directory."""
    base = tmp_path_factory.mktemp("colcon")
    colcon = Path(sys.executable).parent / "colcon"
    result = subprocess.run(
        [
            str(colcon),
            "--log-base",
            str(base / "log"),
            "build",
            "--base-paths",
            str(REPO / "ros2_ws" / "src"),
            "--build-base",
            str(base / "build"),
            "--install-base",
            str(base / "install"),
        ],
        cwd=base,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    # this process imports ropedreamer_ros (readiness) from the install tree too, as the nodes do
    sys.path.insert(0, str(next((base / "install" / "ropedreamer_ros" / "lib").glob("python3*/site-packages"))))
    return base / "install"


class NodeProcess:
    """One node started from the install tree; ``stop`` sends a signal and waits for the exit."""

    def __init__(self, install: Path, executable: str, params: dict, log_dir: Path, ros_args: tuple[str, ...] = ()):
        site = next((install / "ropedreamer_ros" / "lib").glob("python3*/site-packages"))
        env = dict(
            os.environ, PYTHONPATH=os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]), PYTHONUNBUFFERED="1"
        )
        args = [str(install / "ropedreamer_ros" / "lib" / "ropedreamer_ros" / executable), "--ros-args"]
        for name, value in params.items():
            args += ["-p", f"{name}:={value}"]
        args += list(ros_args)
        self.node_name = NODE_NAMES[executable]
        self.log_path = log_dir / f"{executable}-{len(list(log_dir.glob(executable + '-*.log')))}.log"
        self._log = open(self.log_path, "w")
        self.process = subprocess.Popen(args, env=env, cwd=log_dir, stdout=self._log, stderr=subprocess.STDOUT)

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text()

    def wait_for_log(self, text: str, timeout_s: float = 30.0) -> None:
        deadline = time.monotonic() + timeout_s
        while text not in self.log():
            if self.process.poll() is not None:
                raise AssertionError(f"node exited with {self.process.returncode}:\n{self.log()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"{text!r} not logged within {timeout_s} s:\n{self.log()}")
            time.sleep(0.1)

    def wait_ready(self, timeout_s: float = 60.0, namespace: str = "/") -> None:
        """Until the node serves, as the ROS graph shows it (``ropedreamer_ros.readiness``)."""
        import rclpy
        from ropedreamer_ros.readiness import wait_until_ready

        context = rclpy.Context()
        rclpy.init(context=context)
        observer = rclpy.create_node(f"ready_probe_{os.getpid()}", context=context)
        try:
            wait_until_ready(observer, self.node_name, timeout_s, namespace, self.process)
        except RuntimeError as error:
            raise AssertionError(f"{error}:\n{self.log()}") from None
        finally:
            observer.destroy_node()
            context.try_shutdown()

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 15.0) -> int:
        if self.process.poll() is None:
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._log.close()
        return self.process.returncode


@pytest.fixture
def start_node(ros_install, tmp_path):
    """``start_node(executable, ros_args=(...), **params)``; every node started is ended after the
    test (``ros_args``: more ``--ros-args`` arguments, e.g. ``("-r", "__ns:=/r1")``)."""
    started: list[NodeProcess] = []

    def start(executable: str, ros_args: tuple[str, ...] = (), **params) -> NodeProcess:
        node = NodeProcess(ros_install, executable, params, tmp_path, ros_args)
        started.append(node)
        return node

    yield start
    for node in started:  # SIGINT (killed after 5 s): a cleanly ended node leaves the DDS graph at once
        node.stop(signal.SIGINT, timeout_s=5)


@pytest.fixture
def ros_context():
    """rclpy initialised in this process (the test's own node talks to the nodes under test)."""
    import rclpy

    rclpy.init()
    yield rclpy
    rclpy.try_shutdown()


@pytest.fixture
def checkpoint(tmp_path) -> Path:
    """An untrained tiny model for a 10-segment rope (forecasts are wrong but well formed)."""
    import torch

    from ropedreamer_core.models.checkpoint import save_checkpoint
    from ropedreamer_core.models.io import ModelIO
    from ropedreamer_core.models.normalization import Normalizer
    from ropedreamer_core.models.registry import model_config
    from ropedreamer_core.models.rssm import RSSM

    torch.manual_seed(0)
    model = RSSM(model_config("rssm-tiny", n_segments=10))
    d = model.config.state_dim
    state_mean = torch.zeros(d)
    state_mean[3::4] = 1.0  # identity link rotations
    normalizer = Normalizer(state_mean, torch.full((d,), 0.05), torch.full((2,), 0.05))
    path = tmp_path / "tiny10.pt"
    save_checkpoint(
        path, "rssm-tiny", model, ModelIO(model.config, normalizer), {"manifest_hash": "0" * 16}, {"epoch": 0}
    )
    return path
