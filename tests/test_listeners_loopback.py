"""The other listeners of the bench bind 127.0.0.1 by default (issue 30): the Dask cluster of
``./hhbus sweep`` (scheduler, nannies, workers) and the CAN TCP segment's hub. Their sockets are
listed from the processes themselves (psutil), not taken from the arguments."""
from __future__ import annotations

import os
import socket

import psutil


def _inet_sockets(pids) -> list[tuple[int, str, int, str]]:
    out = []
    for pid in pids:
        try:
            for c in psutil.Process(pid).net_connections(kind="inet"):
                out.append((pid, c.laddr.ip, c.laddr.port, c.status))
        except psutil.NoSuchProcess:
            continue
    return out


def test_the_sweep_cluster_listens_on_the_loopback_only():
    from distributed import Client
    from hhbus_analysis.sweep import local_cluster
    cluster = local_cluster(workers=1)
    try:
        with Client(cluster) as client:
            assert client.submit(sum, [1, 2]).result(timeout=60) == 3
            me = psutil.Process(os.getpid())
            pids = [me.pid] + [p.pid for p in me.children(recursive=True)]
            found = _inet_sockets(pids)
    finally:
        cluster.close()
    listening = [s for s in found if s[3] == psutil.CONN_LISTEN]
    assert len(listening) >= 2, found  # the scheduler and at least the worker (and its nanny)
    elsewhere = [s for s in found if s[1] != "127.0.0.1"]
    assert not elsewhere, f"not on the loopback: {elsewhere}"


def test_the_can_tcp_hub_listens_on_the_loopback_by_default():
    from hhbus_can_bench.buses import CanTcpHub
    hub = CanTcpHub(port=0)
    try:
        assert hub.address[0] == "127.0.0.1"
        mine = [s for s in _inet_sockets([os.getpid()]) if s[2] == hub.address[1]]
        assert mine and all(s[1] == "127.0.0.1" for s in mine), mine
        with socket.create_connection(hub.address, timeout=5):
            pass
    finally:
        hub.close()
