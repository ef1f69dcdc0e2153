"""ROS 2 test fixtures: a colcon build of ropedreamer_ros and node processes started from its
install tree (what ``ros2 run`` runs), on loopback with a test-unique domain id."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DOMAIN_ID = str(20 + os.getpid() % 80)


@pytest.fixture(scope="session", autouse=True)
def ros_environment():
    """Every ROS participant of the session (this process and the nodes) stays on loopback."""
    saved = {k: os.environ.get(k) for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")}
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = DOMAIN_ID
    yield
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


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
    for node in started:
        node.stop(signal.SIGKILL if node.process.poll() is None else signal.SIGINT, timeout_s=5)


@pytest.fixture
def ros_context():
    """rclpy initialised in this process (the test's own node talks to the nodes under test)."""
    import rclpy

    rclpy.init()
    yield rclpy
    rclpy.try_shutdown()
