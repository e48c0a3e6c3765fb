"""`hexapod sweep --ray`: real closed-loop runs as tasks on a real two-node Ray cluster on loopback.

Each cluster is real Ray processes on this machine: a head (`ray start --head --block`, its GCS on
a free port, on 127.0.0.2) and a worker node (a second `ray start --address ... --block`, its own
raylet, on 127.0.0.3), each with one CPU, their own temporary folder, no dashboard, a small object
store. The sweep is the real command line (`hexapod sweep DIR --ray 127.0.0.2:PORT --json`).
Checked: the summary is the local mode's (counts, failure, reasons), the runs went to both nodes,
every run's files came back into --out (a failure's run record and MCAP too); a sweep stopped by
SIGTERM cancels its tasks and leaves no run's process on either node; a node killed
(SIGKILL, its raylet and all) in the middle of a run takes that run's processes with it and
Ray runs the task again on a node that joins later; and after each cluster is stopped no
process holds a file of its folder. Counts and fields only, never speed.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from services.courses.__main__ import write_courses
from services.sweep.cluster import lost, materialize, pack
from services.sweep.runner import collect
from services.sweep.summary import summarize
from shared.procs import free_port
from tests.conftest import ROOT

try:
    import ray  # noqa: F401  (only whether it is installed)
    HAVE_RAY = True
except ImportError:
    HAVE_RAY = False

needs_ray = pytest.mark.skipif(not HAVE_RAY, reason="Ray is not installed (pip install '.[cluster]'; "
                                                     "make test installs it)")
TINY = ["distance_m=[0.6,0.7]", "box_count=[1,1]", "start_clear_m=0.25", "goal_clear_m=0.25",
        "box_lateral_m=[0.45,0.55]", "start_heading_offset_deg=[0.0,0.0]", "waypoint_probability=0.0"]
RAY = str(Path(sys.executable).parent / "ray")
ENV = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0",
       # the GCS declares a silent node dead after 3 missed 1 s health checks (Ray's default: 5 of 3 s)
       "RAY_health_check_period_ms": "1000", "RAY_health_check_failure_threshold": "3",
       # the head's Ray Client server starts a server per client and gives it 30 s to answer
       # (Ray's default); a busy 2-core machine once failed that start ("Initialization failure
       # from server")
       "RAY_CLIENT_SERVER_CHECK_CHANNEL_TIMEOUT_S": "120"}


class LoopbackCluster:
    """Ray nodes as processes of this test: each `ray start --block` in its own session."""

    def __init__(self):
        self.temp = Path(tempfile.mkdtemp(prefix="hxray"))   # short: Ray's socket paths must stay < 108 chars
        self.port = free_port("127.0.0.2")
        self.address = f"127.0.0.2:{self.port}"
        self.client_port = free_port("127.0.0.2")
        self.client_address = f"ray://127.0.0.2:{self.client_port}"     # the head's Ray Client server
        self.nodes: dict[str, subprocess.Popen] = {}

    def start(self, name: str, ip: str, cpus: int, head: bool = False) -> subprocess.Popen:
        common = [f"--node-ip-address={ip}", f"--num-cpus={cpus}", "--object-store-memory=200000000", "--block"]
        if head:
            cmd = [RAY, "start", "--head", f"--port={self.port}", f"--ray-client-server-port={self.client_port}",
                   "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={self.temp}", *common]
        else:
            cmd = [RAY, "start", f"--address={self.address}", *common]
        log = open(self.temp / f"{name}.out", "w")
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True, env=ENV)
        log.close()
        self.nodes[name] = proc
        self.wait_nodes(sum(1 for p in self.nodes.values() if p.poll() is None), proc)
        if head:
            self.wait_client_server(proc)
        return proc

    def wait_client_server(self, proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
        """Until the head's Ray Client server takes connections (it starts after the node is up)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                socket.create_connection(("127.0.0.2", self.client_port), timeout=1.0).close()
                return
            except OSError:
                time.sleep(0.3)
        raise AssertionError(f"the head's Ray Client server never answered on port {self.client_port}")

    def client_server_logs(self) -> str:
        """The tails of the head's Ray Client server logs (the proxy's and each client's server's):
        why a client could not join."""
        logs = sorted((self.temp / "session_latest" / "logs").glob("ray_client_server*"))
        return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-1500:]}" for p in logs)

    def active_nodes(self) -> int:
        """Nodes the cluster counts as active now (`ray status`: the GCS's view, not processes)."""
        r = subprocess.run([RAY, "status", f"--address={self.address}"], capture_output=True, text=True,
                           timeout=60, env=ENV)
        active = r.stdout.split("Active:", 1)[-1].split("Pending:", 1)[0] if r.returncode == 0 else ""
        return len(re.findall(r"(?m)^\s*1 node_[0-9a-f]+$", active))

    def wait_nodes(self, n: int, proc: subprocess.Popen, timeout_s: float = 90.0) -> None:
        """Until the cluster counts n active nodes (while the node just started stays up)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and proc.poll() is None:
            if self.active_nodes() == n:
                return
            time.sleep(0.5)
        tails = {k: (self.temp / f"{k}.out").read_text()[-1500:] for k in self.nodes}
        raise AssertionError(f"the cluster never had {n} nodes up: {tails}")

    def _raylets(self) -> list[int]:
        """pids of the raylets of this cluster (their command lines name its temporary folder)."""
        out = subprocess.run(["pgrep", "-f", f"raylet/raylet .*{self.temp}/"], capture_output=True, text=True)
        return [int(x) for x in out.stdout.split()]

    def raylet_of(self, name: str) -> int:
        """The raylet pid of the node `name` (a child of its `ray start`)."""
        start = self.nodes[name].pid
        for pid in self._raylets():
            if _ppid(pid) == start:
                return pid
        raise AssertionError(f"no raylet under node {name}")

    def holders(self) -> list[str]:
        """Processes with a file of this cluster's folder open (its logs, sockets): none once stopped."""
        found = []
        for d in Path("/proc").iterdir():
            if not d.name.isdigit():
                continue
            try:
                fds = list((d / "fd").iterdir())
                if any(str(os.readlink(fd)).startswith(str(self.temp) + "/") for fd in fds):
                    found.append(f"{d.name} {(d / 'cmdline').read_bytes()[:120]!r}")
            except OSError:
                continue
        return found

    def stop(self) -> None:
        """SIGTERM to each node's `ray start` alone (it drains the node and stops its processes; the
        GCS must still answer then), the head last; SIGKILL to a group still there after 60 s."""
        for name in sorted(self.nodes, key=lambda k: k == "head"):
            proc = self.nodes[name]
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait(timeout=10)
        deadline = time.monotonic() + 30.0
        while self.holders() and time.monotonic() < deadline:
            time.sleep(0.5)


def _ppid(pid: int) -> int:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return 0


def _ancestors(pid: int) -> list[int]:
    chain = []
    while pid > 1:
        pid = _ppid(pid)
        chain.append(pid)
    return chain


def _orphan_routers(since_boot_s: float) -> list[str]:
    """`services.router` processes started after `since_boot_s` (CLOCK_BOOTTIME) whose parent is
    gone (adopted by init): a run's router that outlived its run (it has no --robot-id)."""
    hz = os.sysconf("SC_CLK_TCK")
    found = []
    for pid in _pids("-m services.router"):
        if _ppid(pid) != 1:
            continue
        try:
            started = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]) / hz
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()[:120]
        except OSError:
            continue
        if started >= since_boot_s:
            found.append(f"{pid} {cmdline!r}")
    return found


@pytest.fixture
def cluster():
    c = LoopbackCluster()
    t0 = time.clock_gettime(time.CLOCK_BOOTTIME) - 1.0
    try:
        yield c
    finally:
        c.stop()
        left = c.holders()
        shutil.rmtree(c.temp, ignore_errors=True)
        assert not left, f"processes of the test's Ray cluster left running: {left}"
        deadline = time.monotonic() + 15.0              # a run's router stops a moment after its sim
        while (routers := _orphan_routers(t0)) and time.monotonic() < deadline:
            time.sleep(0.3)
        assert not routers, f"a run's router outlived its run: {routers}"


def _pids(pattern: str) -> list[int]:
    r = subprocess.run(["pgrep", "-f", "--", pattern], capture_output=True, text=True)
    return [int(x) for x in r.stdout.split()]


def test_without_ray_the_ray_mode_says_how_to_install_it(tmp_path):
    write_courses(4, 1, tmp_path / "c", TINY)
    code = ("import sys; sys.modules['ray'] = None\n"      # as if Ray were not installed
            "from services.sweep.__main__ import main\n"
            f"raise SystemExit(main([{str(tmp_path / 'c')!r}, '--ray', 'auto', '--out', {str(tmp_path / 'o')!r}]))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "pip install '.[cluster]'" in r.stderr and "Traceback" not in r.stderr


def test_a_texture_image_travels_with_its_scenario(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    (src / "img").mkdir()
    png = bytes(range(256)) * 4
    (src / "img" / "floor.png").write_bytes(png)
    (src / "s.toml").write_text('name = "textured"\nduration_s = 5.0\n[robot]\nstart = [0.0, 0.0, 0.0]\n'
                                '[goal]\nposition = [1.0, 0.0]\n[floor]\ntexture = "img/floor.png"\n')
    (job,) = collect([str(src / "s.toml")])
    assert job.texture == (src / "img" / "floor.png").resolve()
    packed = json.loads(json.dumps({**pack(job), "files": {}}))   # the text part is plain data
    assert packed["toml"].count('texture = "floor.png"') == 1
    there = materialize(pack(job), tmp_path / "node")
    (again,) = collect([str(there.file)])                          # loads as a scenario on the node
    assert again.texture == (tmp_path / "node" / "floor.png").resolve() and again.texture.read_bytes() == png
    assert (again.name, again.duration_s) == (job.name, job.duration_s)


@needs_ray
def test_a_task_ray_gave_up_on_is_an_error_with_its_files(tmp_path):
    import ray.exceptions

    src = tmp_path / "s.toml"
    src.write_text('name = "s"\nduration_s = 5.0\n[robot]\nstart = [0.0, 0.0, 0.0]\n[goal]\nposition = [1.0, 0.0]\n')
    (job,) = collect([str(src)])
    runs = tmp_path / "runs"
    runs.mkdir()
    gone = lost(job, ray.exceptions.WorkerCrashedError(), 4, runs, 12.0)
    assert gone["result"]["error"].startswith("ray: the run's task was lost after 4 tries (WorkerCrashedError: ")
    assert json.loads((runs / "s.json").read_text()) == gone["result"] and "lost after 4 tries" in (runs / "s.log").read_text()
    try:
        raise ValueError("boom")
    except ValueError as exc:
        raised = ray.exceptions.RayTaskError("run_packed", "Traceback ...\nValueError: boom", exc)
    failed = lost(job, raised, 4, runs, 1.0)
    assert failed["result"]["error"] == "ray: the run's task failed on its node (ValueError: boom)"
    s = summarize([gone, failed])
    assert (s["runs"], s["succeeded"], s["errors"]) == (2, 0, 2)
    assert [f["reason"] for f in s["failures"]] == [f"error: {gone['result']['error']}", f"error: {failed['result']['error']}"]


@needs_ray
@pytest.mark.parametrize("scheme, what, start", [("", "Ray head", "--port="),
                                                 ("ray://", "Ray Client server", "--ray-client-server-port=")])
def test_an_address_where_no_head_answers_is_one_line(tmp_path, scheme, what, start):
    write_courses(4, 1, tmp_path / "c", TINY)
    port = free_port("127.0.0.2")
    r = subprocess.run([sys.executable, "-m", "services.cli", "sweep", str(tmp_path / "c"), "--ray",
                        f"{scheme}127.0.0.2:{port}", "--out", str(tmp_path / "o")], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and f"no {what} answers" in r.stderr and f"{scheme}127.0.0.2:{port}" in r.stderr, r.stderr
    assert f"ray start --head {start}{port}" in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr


@needs_ray
@pytest.mark.parametrize("address", ["ray://127.0.0.2", "ray://:10001", "127.0.0.2:port", "ray:/127.0.0.2:1"])
def test_an_address_that_is_no_address_is_one_line(tmp_path, address):
    from services.sweep.cluster import ClusterError, probe

    with pytest.raises(ClusterError, match=r"not HOST:PORT .*ray://HOST:PORT .* or auto"):
        probe(address)


@needs_ray
def test_a_sweep_on_a_two_node_loopback_cluster(tmp_path, cluster):
    pytest.importorskip("pydrake")
    cluster.start("head", "127.0.0.2", 1, head=True)
    cluster.start("worker", "127.0.0.3", 1)
    courses = tmp_path / "courses"
    write_courses(4, 2, courses, TINY)
    late = tmp_path / "no_time.toml"
    late.write_text(re.sub(r"(?m)^duration_s = .*$", "duration_s = 2.0",
                           (courses / "course_0001.toml").read_text()))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "services.cli", "sweep", str(courses), str(late), "--ray",
                        cluster.address, "--ray-cpus", "1", "--record-failed", "--out", str(out), "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600, env=ENV)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s == json.loads((out / "summary.json").read_text())
    assert (s["runs"], s["succeeded"], s["failed"], s["errors"]) == (3, 2, 1, 0), s
    assert s["cluster"]["mode"] == "ray" and s["cluster"]["address"] == cluster.address
    assert len(s["cluster"]["nodes"]) == 2 and s["jobs"] == 2
    # the runs went to both nodes (one CPU each, a run asks for one), each a node of the cluster
    ran_on = [run["ran_on"] for run in s["run_list"]]
    assert set(ran_on) <= set(s["cluster"]["nodes"]) and len(set(ran_on)) == 2, ran_on
    assert r.stderr.count("sweep: [") == 3 and "on node " in r.stderr
    ok = [run for run in s["run_list"] if run["success"]]
    assert sorted((run["seed"], run["index"]) for run in ok) == [(4, 0), (4, 1)]
    # the failure: as in the local mode, and its run record and MCAP came back from its node
    (fail,) = s["failures"]
    assert fail["file"] == str(late) and fail["reason"].startswith("goal missed") and fail["seed"] is None
    assert fail["recording"] == str(out / "runs" / "no_time.mcap")
    assert open(fail["recording"], "rb").read(8) == b"\x89MCAP0\r\n"
    record = json.loads((out / "runs" / "no_time.run.json").read_text())
    assert record["format"] == "hexapod-run-record/1" and record["result"]["sim_time_s"] <= 2.0 + 0.05
    kept = sorted(p.name for p in (out / "runs").iterdir())
    assert kept == sorted(["course_0000.json", "course_0000.log", "course_0001.json", "course_0001.log",
                           "no_time.json", "no_time.log", "no_time.run.json", "no_time.mcap"])
    for run in s["run_list"]:                       # each run's result line, naming the sweep's file
        res = json.loads(Path(out / "runs" / (Path(run["file"]).stem + ".json")).read_text())
        assert res["file"] == run["file"] and res["sim_time_s"] == run["sim_time_s"]
    # isolation as in the local mode: own robot ids, own router ports (in each returned log)
    assert len({run["robot_id"] for run in s["run_list"]}) == 3
    ports = {re.search(r"router tcp/127\.0\.0\.1:(\d+)", open(run["log"]).read()).group(1) for run in s["run_list"]}
    assert len(ports) == 3
    assert _pids(f"--robot-id {s['run_list'][0]['robot_id'].rsplit('-', 2)[0]}-") == []   # nothing of it left
    # a sweep stopped (SIGTERM) while its runs are under way on the nodes cancels its tasks and
    # their runs stop whole: exit 130, no process of theirs left on either node
    proc = subprocess.Popen([sys.executable, "-m", "services.cli", "sweep", str(courses), "--ray", cluster.address,
                             "--ray-cpus", "1", "--out", str(tmp_path / "stopped")], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    robot = f"--robot-id sweep{proc.pid}-"
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline and len(_pids(robot)) < 6 and proc.poll() is None:
        time.sleep(0.3)
    assert len(_pids(robot)) >= 6, "the two runs never got under way"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=90)
    assert proc.returncode == 130 and "interrupted" in err, (proc.returncode, err[:3000], err[-1500:])
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and _pids(robot):
        time.sleep(0.3)
    assert _pids(robot) == []


@needs_ray
def test_a_sweep_through_ray_client_from_a_machine_off_the_cluster(tmp_path, cluster):
    """--ray ray://HOST:PORT: the sweep is no node of the cluster (Ray Client, through the head's
    client server), and its runs and their files are those of a driver on a node."""
    pytest.importorskip("pydrake")
    cluster.start("head", "127.0.0.2", 1, head=True)
    write_courses(4, 1, tmp_path / "c", TINY)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "services.cli", "sweep", str(tmp_path / "c"), "--ray",
                        cluster.client_address, "--ray-cpus", "1", "--out", str(out), "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=400, env=ENV)
    assert r.returncode == 0, (r.stderr[-3000:], cluster.client_server_logs())
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert (s["runs"], s["succeeded"], s["errors"]) == (1, 1, 0), s
    assert s["cluster"]["mode"] == "ray" and s["cluster"]["address"] == cluster.client_address
    (run,) = s["run_list"]
    assert run["ran_on"] in s["cluster"]["nodes"] and len(s["cluster"]["nodes"]) == 1
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["course_0000.json", "course_0000.log"]
    assert json.loads((out / "runs" / "course_0000.json").read_text())["file"] == run["file"]


@needs_ray
def test_a_run_whose_node_is_killed_runs_again_on_a_node_that_joins(tmp_path, cluster):
    pytest.importorskip("pydrake")
    cluster.start("head", "127.0.0.2", 0, head=True)           # the head runs nothing
    cluster.start("a", "127.0.0.3", 1)
    write_courses(4, 1, tmp_path / "c", TINY)
    out = tmp_path / "out"
    sweep = subprocess.Popen([sys.executable, "-m", "services.cli", "sweep", str(tmp_path / "c"), "--ray",
                              cluster.address, "--ray-cpus", "1", "--out", str(out), "--json"], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    try:
        # the run is under way on node a: its sim and at least two of its services are up
        robot = f"--robot-id sweep{sweep.pid}-0-1"
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and len(_pids(robot)) < 3:
            time.sleep(0.3)
        first = _pids(robot)
        assert len(first) >= 3, f"the run never started: {sweep.poll()}"
        sim = next(p for p in first if "services.sim" in Path(f"/proc/{p}/cmdline").read_bytes().decode(errors="replace"))
        raylet_a = cluster.raylet_of("a")
        assert raylet_a in _ancestors(sim)
        os.killpg(cluster.nodes["a"].pid, signal.SIGKILL)    # node a's group: its ray start, raylet, agents
        cluster.nodes["a"].wait(timeout=10)
        # the run's processes go with their node (their task's worker died; each gets SIGTERM)
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and any(Path(f"/proc/{p}").exists() for p in first):
            time.sleep(0.3)
        assert not [p for p in first if Path(f"/proc/{p}").exists()], "the lost node's run was left running"
        cluster.start("b", "127.0.0.4", 1)
        stdout, stderr = sweep.communicate(timeout=400)
    finally:
        if sweep.poll() is None:
            sweep.send_signal(signal.SIGTERM)
            sweep.communicate(timeout=60)
    assert sweep.returncode == 0, stderr[-3000:]
    s = json.loads(stdout.strip().splitlines()[-1])
    assert (s["runs"], s["succeeded"], s["errors"]) == (1, 1, 0), s
    head_id = next(n for n, cpus in s["cluster"]["nodes"].items() if cpus == 0.0)
    a_id = next(n for n, cpus in s["cluster"]["nodes"].items() if cpus == 1.0)
    (run,) = s["run_list"]
    assert run["ran_on"] not in (head_id, a_id) and run["attempts"] == 1
    assert json.loads((out / "runs" / "course_0000.json").read_text())["goal_reached"]
