#!/usr/bin/env python3
"""The explorer under a hostile client, on loopback, in bounded loops.

    tests/reliability.py [--sap target/release/sap] [--kills 20] [--overload-secs 20] [--only a,b]

Starts `sap serve` on a free port with a scratch data folder and runs, in turn:
  race      20 concurrent uploads of one layout, 5 rounds: every answer 201
  kill      uploads in flight, then kill -9, then a restart, --kills times:
            every upload answered 201 is listed and intact, no temporary file left
  slow      connections that send half a request head: each is closed by the
            server near its header deadline, while /healthz answers
  drain     SIGTERM with a slow client connected and a rollout running: the
            server exits within its drain bound
  overload  rollouts at four times the workers, beside score maps and /healthz:
            statuses and latency percentiles of each
  trickle   request bodies sent a byte every 2 s: each cut (408) near the body
            deadline, however the bytes keep coming
  nonreader answers asked for and never read: each connection closed near the
            write deadline
  abandon   long rollouts whose clients leave after 0.3 s: how soon a worker
            takes a new rollout again
  pictures  noisy 2048x32 platformer uploads with their pictures fetched: the
            server's resident memory stays near the picture cache's bound
Prints a JSON report (and writes it with --out). Exit status 1 if any check fails.
Standard library only.
"""

import argparse
import http.client
import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

FAILURES = []


def check(ok, what):
    if not ok:
        FAILURES.append(what)
        print(f"FAIL: {what}", file=sys.stderr)


class Server:
    def __init__(self, sap, data):
        self.proc = subprocess.Popen(
            [sap, "serve", "--addr", "127.0.0.1:0", "--data", data],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            env={**os.environ, "RUST_LOG": "error"},
        )
        line = self.proc.stdout.readline().decode()
        host_port = line.strip().removeprefix("SAP Explorer at http://").rstrip("/")
        host, port = host_port.rsplit(":", 1)
        self.host, self.port = host, int(port)

    def request(self, method, path, body=None, timeout=60):
        c = http.client.HTTPConnection(self.host, self.port, timeout=timeout)
        headers = {"connection": "close"}
        data = None
        if body is not None:
            data = json.dumps(body).encode()
            headers["content-type"] = "application/json"
        t = time.monotonic()
        try:
            c.request(method, path, data, headers)
            r = c.getresponse()
            payload = r.read()
            return r.status, payload, time.monotonic() - t
        except (OSError, http.client.HTTPException):
            return None, b"", time.monotonic() - t
        finally:
            c.close()

    def stop(self, sig=signal.SIGTERM):
        self.proc.send_signal(sig)
        self.proc.wait(timeout=60)


def layout(seed):
    rng = random.Random(seed)
    return "".join(
        "".join(rng.choice("0123456789abcdef.") for _ in range(8)) + "\n" for _ in range(8)
    )


def upload(server, text, name="r"):
    return server.request("POST", "/api/levels", {"world": "gridworld", "name": name, "text": text})


def percentile(values, p):
    if not values:
        return None
    values = sorted(values)
    return round(values[min(len(values) - 1, int(p / 100 * len(values)))] * 1000, 1)


def race(sap, data):
    s = Server(sap, data)
    statuses = {}
    lock = threading.Lock()
    for round_ in range(5):
        text = layout(10_000 + round_)

        def post():
            status, _, _ = upload(s, text, "same")
            with lock:
                statuses[status] = statuses.get(status, 0) + 1

        threads = [threading.Thread(target=post) for _ in range(20)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    s.stop()
    check(statuses == {201: 100}, f"race: every upload 201, got {statuses}")
    return {"uploads": 100, "statuses": {str(k): v for k, v in statuses.items()}}


def kill(sap, data, kills):
    """Each round in a folder of its own (a store's quota is 500 uploads)."""
    totals = {"acknowledged": 0, "refused_507": 0, "answers_5xx": 0, "lost": 0, "corrupt": 0,
              "orphans_left_by_kill": 0, "orphans_after_restart": 0}
    for k in range(kills):
        folder = os.path.join(data, str(k))
        acknowledged, statuses = {}, []
        lock = threading.Lock()
        s = Server(sap, folder)
        stop = threading.Event()

        def uploader(base):
            n = 0
            while not stop.is_set():
                text = layout(base * 1_000_000 + n)
                n += 1
                status, body, _ = upload(s, text)
                with lock:
                    statuses.append(status)
                    if status == 201:
                        acknowledged[json.loads(body)["id"]] = text

        threads = [threading.Thread(target=uploader, args=(k * 8 + i,)) for i in range(8)]
        for t in threads:
            t.start()
        time.sleep(random.Random(k).uniform(0.2, 0.8))
        s.proc.kill()
        s.proc.wait()
        stop.set()
        for t in threads:
            t.join()
        store = os.path.join(folder, "gridworld")
        totals["orphans_left_by_kill"] += sum(f.endswith(".tmp") for f in os.listdir(store))
        s = Server(sap, folder)
        orphans = [f for f in os.listdir(store) if f.endswith(".tmp")]
        status, body, _ = s.request("GET", "/api/levels?world=gridworld")
        listed = {l["id"] for l in json.loads(body)} if status == 200 else set()
        for i, text in acknowledged.items():
            if i not in listed:
                totals["lost"] += 1
                continue
            status, body, _ = s.request("GET", f"/api/levels/{i}?world=gridworld")
            rows = json.loads(body)["rows"] if status == 200 else []
            totals["corrupt"] += rows != text.splitlines()
        s.stop()
        totals["acknowledged"] += len(acknowledged)
        totals["refused_507"] += statuses.count(507)
        totals["answers_5xx"] += sum(1 for x in statuses if x and x >= 500 and x != 507)
        totals["orphans_after_restart"] += len(orphans)
    for what in ["answers_5xx", "lost", "corrupt", "orphans_after_restart"]:
        check(totals[what] == 0, f"kill: {what} = {totals[what]}")
    return {"kills": kills, **totals}


def half_head(server):
    s = socket.create_connection((server.host, server.port))
    s.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n")
    return s


def slow(sap, data):
    s = Server(sap, data)
    limits = json.loads(s.request("GET", "/api/limits")[1])
    t0 = time.monotonic()
    conns = [half_head(s) for _ in range(50)]
    healthz = [s.request("GET", "/healthz")[2] for _ in range(20)]
    held = []
    for c in conns:
        c.settimeout(60)
        try:
            while c.recv(4096):
                pass
        except OSError:
            pass
        held.append(time.monotonic() - t0)
        c.close()
    s.stop()
    bound = limits["header_timeout_secs"]
    check(max(held) < bound + 5, f"slow: held {max(held):.1f} s, deadline {bound} s")
    check(percentile(healthz, 99) < 1000, "slow: /healthz slow beside slow clients")
    return {
        "connections": len(conns),
        "header_timeout_secs": bound,
        "closed_after_secs_max": round(max(held), 2),
        "healthz_p99_ms": percentile(healthz, 99),
    }


def drain(sap, data):
    s = Server(sap, data)
    limits = json.loads(s.request("GET", "/api/limits")[1])
    slow_client = half_head(s)
    answer = {}
    body = {"level": "train", "method": "mbhp", "max_steps": 2000}
    rollout = threading.Thread(
        target=lambda: answer.update(status=s.request("POST", "/api/rollouts", body)[0])
    )
    rollout.start()
    time.sleep(1.0)
    t = time.monotonic()
    s.proc.send_signal(signal.SIGTERM)
    s.proc.wait(timeout=120)
    took = time.monotonic() - t
    rollout.join()
    slow_client.close()
    bound = limits["drain_secs"]
    check(took <= bound + 1, f"drain: exited after {took:.1f} s, bound {bound} s")
    check(s.proc.returncode == 0, f"drain: exit status {s.proc.returncode}")
    return {
        "drain_secs": bound,
        "exited_after_secs": round(took, 2),
        "exit_status": s.proc.returncode,
        "rollout_in_flight_answered": answer.get("status"),
    }


def connection_lifetime(s, send, limit):
    """Seconds until the server closes a connection after `send(socket)` (or `limit`)."""
    c = socket.create_connection((s.host, s.port))
    t = time.monotonic()
    got = b""
    try:
        send(c)
        c.settimeout(limit)
        while time.monotonic() - t < limit:
            chunk = c.recv(4096)
            if not chunk:
                break
            got += chunk
    except OSError:
        pass
    c.close()
    return time.monotonic() - t, got


def trickle(sap, data):
    s = Server(sap, data)
    bound = json.loads(s.request("GET", "/api/limits")[1])["body_timeout_secs"]
    results = []

    def one(_):
        def send(c):
            c.sendall(b"POST /api/levels HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                      b"content-type: application/json\r\ncontent-length: 100000\r\n\r\n")
            c.settimeout(2)
            for _ in range(60):
                c.sendall(b" ")
                try:
                    if c.recv(4096, socket.MSG_PEEK):
                        return
                except socket.timeout:
                    pass
        results.append(connection_lifetime(s, send, 90))

    threads = [threading.Thread(target=one, args=(i,)) for i in range(20)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    s.stop()
    held = [took for took, _ in results]
    answered_408 = sum(got.startswith(b"HTTP/1.1 408") for _, got in results)
    check(max(held) < bound + 5, f"trickle: held {max(held):.1f} s, deadline {bound} s")
    check(answered_408 == len(results), f"trickle: {answered_408} of {len(results)} answered 408")
    return {"connections": len(results), "body_timeout_secs": bound,
            "closed_after_secs_max": round(max(held), 2), "answered_408": answered_408}


def nonreader(sap, data):
    s = Server(sap, data)
    bound = json.loads(s.request("GET", "/api/limits")[1])["write_timeout_secs"]
    conns = []
    for _ in range(8):
        c = socket.socket()
        c.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        c.connect((s.host, s.port))
        c.sendall(b"GET /api/openapi.json HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n" * 400)
        conns.append(c)
    t0 = time.monotonic()
    time.sleep(bound + 5)
    answered = []
    for c in conns:
        c.settimeout(30)
        got = b""
        try:
            while True:
                chunk = c.recv(1 << 16)
                if not chunk:
                    break
                got += chunk
        except OSError:
            pass
        answered.append(got.count(b"HTTP/1.1 200"))
        c.close()
    s.stop()
    cut = sum(n < 400 for n in answered)
    check(cut == len(conns), f"nonreader: {cut} of {len(conns)} connections cut")
    return {"connections": len(conns), "write_timeout_secs": bound,
            "waited_secs": round(time.monotonic() - t0, 1),
            "answers_before_the_cut_max": max(answered), "asked": 400}


def abandon(sap, data):
    s = Server(sap, data)
    workers = json.loads(s.request("GET", "/api/limits")[1])["rollout_workers"]
    body = json.dumps({"world": "gridworld", "level": "train", "method": "sap", "seed": 3,
                       "max_steps": 2000, "horizon": 16, "samples": 512}).encode()
    for _ in range(workers):
        c = socket.create_connection((s.host, s.port))
        c.sendall(b"POST /api/rollouts HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                  b"content-type: application/json\r\ncontent-length: %d\r\n\r\n" % len(body) + body)
        time.sleep(0.3)
        c.close()
    t = time.monotonic()
    small = {"world": "gridworld", "level": "train", "method": "sap", "max_steps": 5}
    freed_after = None
    while time.monotonic() - t < 30:
        if s.request("POST", "/api/rollouts", small)[0] == 200:
            freed_after = time.monotonic() - t
            break
        time.sleep(0.05)
    statuses = {}
    for _ in range(20):
        st = str(s.request("POST", "/api/rollouts", small)[0])
        statuses[st] = statuses.get(st, 0) + 1
    s.stop()
    check(freed_after is not None and freed_after < 2, f"abandon: workers freed after {freed_after}")
    check(statuses == {"200": 20}, f"abandon: later rollouts {statuses}")
    return {"abandoned": workers, "freed_after_secs": freed_after and round(freed_after, 2),
            "later_rollouts": statuses}


def rss_mib(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return None


def pictures(sap, data):
    s = Server(sap, data)
    cap = json.loads(s.request("GET", "/api/limits")[1])["picture_cache_bytes_per_world"]
    before = rss_mib(s.proc.pid)
    statuses, sizes = {}, []
    for i in range(110):
        rng = random.Random(i)
        rows = ["".join(rng.choice("-----S?") for _ in range(2048)) for _ in range(30)]
        text = "\n".join(rows + ["X" * 2048] * 2) + "\n"
        st, body, _ = s.request("POST", "/api/levels", {"world": "platformer", "name": f"noise{i}", "text": text})
        statuses[str(st)] = statuses.get(str(st), 0) + 1
        if st == 201:
            level = json.loads(body)["id"]
            st, png, _ = s.request("GET", f"/api/levels/{level}/png?world=platformer")
            sizes.append(len(png))
    after = rss_mib(s.proc.pid)
    s.stop()
    grew = after - before
    check(statuses.get("201") == 110, f"pictures: uploads {statuses}")
    check(grew < cap / 2**20 + 150, f"pictures: resident memory grew {grew:.0f} MiB")
    return {"uploads": 110, "picture_bytes_mean": sum(sizes) // max(len(sizes), 1),
            "picture_cache_mib": cap / 2**20, "rss_before_mib": round(before),
            "rss_after_mib": round(after), "unbounded_would_be_mib": round(sum(sizes) / 2**20)}


def overload(sap, data, secs):
    s = Server(sap, data)
    workers = json.loads(s.request("GET", "/api/limits")[1])["rollout_workers"]
    stop = threading.Event()
    results = {"rollout": [], "heatmap": [], "healthz": []}
    lock = threading.Lock()

    def loop(kind, method, path, body):
        while not stop.is_set():
            status, _, took = s.request(method, path, body)
            with lock:
                results[kind].append((status, took))

    rollout = {"level": "train", "method": "mbhp", "max_steps": 300}
    heatmap = {"world": "gridworld", "level": "test-1"}
    threads = [
        threading.Thread(target=loop, args=("rollout", "POST", "/api/rollouts", rollout))
        for _ in range(4 * workers)
    ]
    threads.append(threading.Thread(target=loop, args=("heatmap", "POST", "/api/scores/heatmap", heatmap)))
    threads.append(threading.Thread(target=loop, args=("healthz", "GET", "/healthz", None)))
    for t in threads:
        t.start()
    time.sleep(secs)
    stop.set()
    for t in threads:
        t.join()
    s.stop()
    report = {"rollout_workers": workers, "rollout_threads": 4 * workers, "secs": secs}
    for kind, rs in results.items():
        statuses = {}
        for status, _ in rs:
            statuses[str(status)] = statuses.get(str(status), 0) + 1
        ok = [took for status, took in rs if status == 200]
        report[kind] = {
            "requests": len(rs),
            "statuses": statuses,
            "p50_ms": percentile(ok, 50),
            "p99_ms": percentile(ok, 99),
        }
        bad = [k for k in statuses if k not in ("200", "503")]
        check(not bad, f"overload: {kind} answered {statuses}")
    check("200" in report["rollout"]["statuses"], "overload: no rollout served")
    check("503" not in report["heatmap"]["statuses"], "overload: score maps were shed")
    check(report["heatmap"]["p99_ms"] is not None and report["heatmap"]["p99_ms"] < 1000,
          "overload: score maps slow")
    return report


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sap", default="target/release/sap")
    p.add_argument("--kills", type=int, default=20)
    p.add_argument("--overload-secs", type=float, default=20)
    p.add_argument("--out")
    p.add_argument("--only", help="comma-separated sections to run (default: all)")
    a = p.parse_args()
    only = set(a.only.split(",")) if a.only else None
    report = {}
    with tempfile.TemporaryDirectory() as scratch:
        for name, run in [
            ("race", lambda d: race(a.sap, d)),
            ("kill", lambda d: kill(a.sap, d, a.kills)),
            ("slow", lambda d: slow(a.sap, d)),
            ("drain", lambda d: drain(a.sap, d)),
            ("overload", lambda d: overload(a.sap, d, a.overload_secs)),
            ("trickle", lambda d: trickle(a.sap, d)),
            ("nonreader", lambda d: nonreader(a.sap, d)),
            ("abandon", lambda d: abandon(a.sap, d)),
            ("pictures", lambda d: pictures(a.sap, d)),
        ]:
            if only and name not in only:
                continue
            data = os.path.join(scratch, name)
            os.makedirs(data)
            t = time.monotonic()
            report[name] = run(data)
            print(f"{name}: {json.dumps(report[name])} ({time.monotonic() - t:.0f} s)", file=sys.stderr)
    report["failures"] = FAILURES
    text = json.dumps(report, indent=2)
    print(text)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text + "\n")
    sys.exit(1 if FAILURES else 0)


if __name__ == "__main__":
    main()
