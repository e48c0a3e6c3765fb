"""`hexapod sweep --ray`'s connection (services.sweep.cluster.connect): which failures of Ray's
init are tried again, what is said, and the one-line error. Ray itself is a stand-in here (its
init's failures as Ray Client raises them); the real clusters are tests/sim/test_sweep_ray.py."""

from __future__ import annotations

import pytest


class _FlakyRay:
    """ray.init that fails as Ray Client does when the head's client server cannot start a
    server for this client, `fails` times, then connects."""

    def __init__(self, fails: int, exc: type[Exception] = ConnectionAbortedError):
        self.fails, self.exc, self.calls = fails, exc, 0

    def init(self, **kw):
        self.calls += 1
        if self.calls <= self.fails:
            raise self.exc("Initialization failure from server:\nTraceback (most recent call last):\n"
                           "  File \"proxier.py\", line 771, in Datapath\n"
                           "RuntimeError: Starting Ray client server failed. See ray_client_server_23000.err")


def _connect(monkeypatch, ray):
    from services.sweep import cluster

    monkeypatch.setattr(cluster, "import_ray", lambda: ray)
    monkeypatch.setattr(cluster, "probe", lambda address: None)
    said: list[str] = []
    return cluster, said, lambda: cluster.connect("ray://127.0.0.2:10001", said.append, pause_s=0.0)


def test_a_failed_client_server_start_is_tried_again_and_said(monkeypatch):
    ray = _FlakyRay(fails=2)
    _, said, connect = _connect(monkeypatch, ray)
    assert connect() is ray
    assert ray.calls == 3 and len(said) == 2
    assert "Starting Ray client server failed" in said[0] and "(2 of 3)" in said[0] and "(3 of 3)" in said[1]


def test_a_client_server_that_never_starts_is_one_line_with_the_server_s_reason(monkeypatch):
    ray = _FlakyRay(fails=5)
    cluster, said, connect = _connect(monkeypatch, ray)
    with pytest.raises(cluster.ClusterError) as e:
        connect()
    assert ray.calls == 3 and len(said) == 2
    msg = str(e.value)
    assert "\n" not in msg and "after 3 tries" in msg
    assert "Initialization failure from server: RuntimeError: Starting Ray client server failed" in msg


def test_other_connection_errors_are_not_tried_again(monkeypatch):
    ray = _FlakyRay(fails=1, exc=ConnectionError)
    cluster, said, connect = _connect(monkeypatch, ray)
    with pytest.raises(cluster.ClusterError, match="cannot join the cluster: Initialization failure from server: "
                                                   "RuntimeError: Starting"):
        connect()
    assert ray.calls == 1 and said == []
