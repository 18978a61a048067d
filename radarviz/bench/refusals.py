"""``python -m radarviz.bench.refusals [--requests N] [--json FILE]``: the guarded server's memory under
refused requests, each with a different ``Host`` header (a DNS-rebinding probe, or a scanner).

A child process runs a viser server behind :mod:`radarviz.webguard` (``guarded_server`` on 127.0.0.1,
port 0, a token: the server ``radarviz serve`` starts, without a session); this process sends it
requests over loopback and reads the child's resident set size (VmRSS, /proc) after a warm-up of 1 000
requests, after ``N`` refused requests that all name the same foreign host, and after ``N`` more that
each name a different one (``h<i>-xxx...example.com``, ``--host-chars`` long: 4 000 by default, half of
what websockets accepts in a header line). The refusal log counts by a fixed reason, so the
distinct hosts should cost no more than the same host; the issue's target is under 5 MB for 20 000.
Run with another checkout on ``PYTHONPATH`` to measure that code the same way.
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import time
from pathlib import Path

MB = 2**20


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc")


def _serve() -> None:
    """Child: start the guarded server, print its port, answer 'state' lines with the refusal log size."""
    from radarviz.webguard import Guard, guarded_server, new_token

    guard = Guard(bound="127.0.0.1", token=new_token())
    server = guarded_server("127.0.0.1", 0, guard)
    print(server.get_port(), flush=True)
    for line in sys.stdin:
        if line.strip() == "state":
            with guard._lock:
                print(json.dumps({"keys": len(guard.refused), "count": sum(guard.refused.values()),
                                  "key_bytes": sum(len(k) for k in guard.refused)}), flush=True)
        elif line.strip() == "stop":
            break
    server.stop()


def _request(port: int, host: str) -> int:
    """One GET / with ``Host: host`` on a fresh connection; the HTTP status code."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(f"GET / HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n".encode())
        head = b""
        while b"\r\n" not in head:
            chunk = s.recv(4096)
            if not chunk:
                break
            head += chunk
        while s.recv(4096):
            pass
    parts = head.split(b" ", 2)
    return int(parts[1]) if len(parts) > 1 and parts[1].isdigit() else -1


def _host(name: str, length: int) -> str:
    """``name`` padded to ``length`` characters with a long first label (a valid-looking host name)."""
    pad = max(0, length - len(name) - len(".example.com") - 1)
    return f"{name}-{'x' * pad}.example.com"


def measure(n: int, host_chars: int = 4000) -> dict:
    child = subprocess.Popen([sys.executable, "-m", "radarviz.bench.refusals", "--serve"], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    assert child.stdin is not None and child.stdout is not None
    try:
        port = int(child.stdout.readline())

        def state() -> dict:
            child.stdin.write("state\n")  # type: ignore[union-attr]
            child.stdin.flush()  # type: ignore[union-attr]
            return json.loads(child.stdout.readline())  # type: ignore[union-attr]

        def send(hosts) -> tuple[float, int]:
            t0 = time.perf_counter()
            codes = [_request(port, h) for h in hosts]
            time.sleep(0.5)  # let the server finish closing the last connections
            refused = sum(c == 403 for c in codes)
            return time.perf_counter() - t0, refused

        send(_host(f"w{i}", host_chars) for i in range(1000))  # warm-up: allocator, caches, the first log entries
        rss0 = _rss_mb(child.pid)
        same = _host("same", host_chars)
        t_same, r_same = send(same for _ in range(n))
        rss1 = _rss_mb(child.pid)
        t_dist, r_dist = send(_host(f"h{i}", host_chars) for i in range(n))
        rss2 = _rss_mb(child.pid)
        log = state()
        child.stdin.write("stop\n")
        child.stdin.flush()
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    return {"requests": n, "host_chars": host_chars, "rss_after_warmup_mb": rss0, "same_host": {"refused": r_same, "seconds": t_same,
            "rss_growth_mb": rss1 - rss0}, "distinct_hosts": {"refused": r_dist, "seconds": t_dist,
            "rss_growth_mb": rss2 - rss1}, "refusal_log": log, "target_mb": 5.0}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m radarviz.bench.refusals", description=__doc__.splitlines()[0])
    p.add_argument("--requests", type=int, default=20000, metavar="N", help="refused requests per phase")
    p.add_argument("--host-chars", type=int, default=4000, metavar="L",
                   help="length of each Host header value (websockets accepts header lines up to 8 KiB)")
    p.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    p.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.serve:
        _serve()
        return 0
    r = measure(args.requests, args.host_chars)
    print(f"guarded server, {r['requests']} refused requests per phase, Host headers of {r['host_chars']} "
          f"characters (RSS after a 1000-request warm-up: "
          f"{r['rss_after_warmup_mb']:.1f} MiB)")
    for name in ("same_host", "distinct_hosts"):
        row = r[name]
        print(f"  {name.replace('_', ' '):<15} {row['refused']:6d} refused in {row['seconds']:6.1f} s   "
              f"RSS growth {row['rss_growth_mb']:+7.2f} MiB")
    log = r["refusal_log"]
    print(f"  refusal log: {log['keys']} reasons, {log['count']} refusals counted, {log['key_bytes']} bytes of keys "
          f"(target: distinct-host growth under {r['target_mb']:g} MB)")
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
