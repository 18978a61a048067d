"""core.cluster: the --ray forms, and map_tasks on a local cluster (results in item order, shared values)."""

from __future__ import annotations

import pytest

from core.cluster.connect import ClusterSpec, parse_spec
from core.errors import DataError


def test_parse_spec_forms() -> None:
    assert parse_spec(None) is None
    assert parse_spec("local", 2) == ClusterSpec(None, 2)
    assert parse_spec("auto").address == "auto"
    assert parse_spec("10.0.0.5:6379").address == "10.0.0.5:6379"
    assert parse_spec("ray://head:10001").address == "ray://head:10001"
    for bad in ("", "head", "head:", ":6379", "head:99999", "head:port"):
        with pytest.raises(DataError):
            parse_spec(bad)


def test_map_tasks_in_item_order_with_shared_values() -> None:
    pytest.importorskip("ray")
    from core.cluster.tasks import map_tasks

    seen: list[tuple[int, int]] = []
    # a builtin: Ray workers import the task function by name, and a test module is not importable there
    out, times = map_tasks(ClusterSpec(None, 2), pow, list(range(7)), shared={"exp": 3},
                           progress=lambda d, n: seen.append((d, n)))
    assert out == [x ** 3 for x in range(7)]
    assert times.tasks == 7 and seen[-1] == (7, 7)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


@pytest.mark.timeout(300)  # without the check this hangs: ray.init retries such an address for ever
def test_an_address_where_nothing_listens_is_one_line_at_once(tmp_path, capsys) -> None:
    """ray.init retries an address with no head for ever; the command says so in one line, exit 2,
    before it loads anything."""
    import socket

    from core.cluster.connect import check_reachable
    from radarviz.cli import main as cli

    with socket.socket() as s:  # a port that was free a moment ago: nothing listens on it
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(DataError, match="no Ray head answers"):
        check_reachable(parse_spec(f"127.0.0.1:{port}"))
    check_reachable(parse_spec("local"))  # nothing to check
    rc = cli(["eval", "--checkpoint", "bundled", "--data", "synthetic:urban:seed=3,duration_s=1",
              "--out", str(tmp_path / "rep"), "--ray", f"ray://127.0.0.1:{port}"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "no Ray head answers" in err, err
    assert not (tmp_path / "rep").exists()


def test_a_server_that_is_not_a_ray_head_is_refused_and_a_real_head_passes() -> None:
    """check_reachable speaks the first bytes of gRPC: an HTTP server there is refused, a silent one
    too (after the timeout), and the GCS of a real local Ray cluster passes."""
    import http.server
    import socket
    import threading

    from core.cluster.connect import check_reachable

    srv = http.server.HTTPServer(("127.0.0.1", 0), http.server.BaseHTTPRequestHandler)
    srv.RequestHandlerClass.log_message = lambda *a: None  # type: ignore[method-assign]
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    try:
        with pytest.raises(DataError, match="not a Ray head"):
            check_reachable(parse_spec(f"127.0.0.1:{srv.server_address[1]}"))
    finally:
        srv.shutdown()
        srv.server_close()
        t.join()
    with socket.socket() as quiet:  # accepts (the kernel's backlog) and never says a word
        quiet.bind(("127.0.0.1", 0))
        quiet.listen(1)
        with pytest.raises(DataError, match="does not answer as a Ray head"):
            check_reachable(parse_spec(f"127.0.0.1:{quiet.getsockname()[1]}"), timeout_s=1.0)
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=1, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    try:
        check_reachable(parse_spec(ray.get_runtime_context().gcs_address))
    finally:
        ray.shutdown()
