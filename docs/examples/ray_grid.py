#!/usr/bin/env python3
"""Run a `sap grid` job list on Ray: every job a task, after the jobs it needs.

    sap grid docs/examples/grids/mario-reproduction.toml > jobs.jsonl
    python docs/examples/ray_grid.py jobs.jsonl --sap target/release/sap

Without --address it starts a local cluster (loopback) with --cpus CPUs; with
one (`ray start --head` on a node, `--address auto` beside it) the jobs run
across its nodes, which must see the working folder at the same path (shared
storage), and a `sap` at --sap. A job whose `done` file exists is skipped, so
a stopped run resumes. A failed job is retried (--retries): each writes one
folder, atomically where it matters, so a re-run overwrites what a killed one
left. Each job's output goes to LOGS/<id>.log. The job list's last jobs are
the merges, so when this returns, the reports are there. Exit status 1 when a
job still failed after its retries; the jobs after it are not run.

Requires `ray` (docs/examples/requirements-ray.txt).
"""

import argparse
import json
import os
import subprocess
import sys
import time

import ray


def read_jobs(path):
    """The job list, checked: unique ids, every need an earlier job."""
    jobs, seen = [], set()
    with open(path, encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                job = json.loads(line)
                missing = [k for k in ("id", "needs", "argv", "done", "cpus") if k not in job]
            except json.JSONDecodeError as e:
                sys.exit(f"{path}:{n}: not a JSON line: {e}")
            if missing:
                sys.exit(f"{path}:{n}: a job needs {', '.join(missing)}")
            if job["id"] in seen:
                sys.exit(f"{path}:{n}: job {job['id']} is listed twice")
            for need in job["needs"]:
                if need not in seen:
                    sys.exit(f"{path}:{n}: {job['id']} needs {need}, which is not listed before it")
            seen.add(job["id"])
            jobs.append(job)
    return jobs


def log_path(logs, job_id):
    return os.path.join(logs, job_id.replace("/", "_") + ".log")


@ray.remote
def run_job(job, sap, cwd, logs, *needs):
    """Runs one job's command; `needs` are the results of the jobs it needs
    (Ray starts this task once they are done). Raises on failure, so Ray
    retries it."""
    done = os.path.join(cwd, job["done"])
    if os.path.exists(done):
        return job["id"], 0.0, "skipped"
    argv = [sap] + job["argv"][1:]
    os.makedirs(logs, exist_ok=True)
    start = time.monotonic()
    with open(log_path(logs, job["id"]), "w", encoding="utf-8") as log:
        code = subprocess.run(argv, cwd=cwd, stdout=log, stderr=subprocess.STDOUT).returncode
    if code != 0:
        raise RuntimeError(f"{job['id']}: exit status {code} (log: {log_path(logs, job['id'])})")
    if not os.path.exists(done):
        raise RuntimeError(f"{job['id']}: finished without writing {job['done']}")
    return job["id"], time.monotonic() - start, "ran"


def progress(done, total, start, last=None):
    """A bar on a terminal; a line per finished job in a log."""
    seconds = time.monotonic() - start
    if sys.stderr.isatty():
        filled = 30 * done // max(total, 1)
        bar = "=" * filled + " " * (30 - filled)
        print(f"\r[{bar}] {done}/{total} jobs done, {seconds:7.1f} s", end="", file=sys.stderr, flush=True)
    elif last is not None:
        print(f"{done}/{total} jobs done, {seconds:.1f} s: {last}", file=sys.stderr, flush=True)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("jobs", help="a job list (`sap grid FILE.toml > jobs.jsonl`)")
    p.add_argument("--sap", default="sap", help="the sap binary every node runs (default: sap on PATH)")
    p.add_argument("--address", help="a running Ray cluster (default: start a local one)")
    p.add_argument("--cpus", type=int, default=os.cpu_count(), help="CPUs of the local cluster")
    p.add_argument("--retries", type=int, default=2, help="re-runs of a failed job")
    p.add_argument("--logs", help="folder of the jobs' logs (default: JOBS.logs)")
    a = p.parse_args()
    jobs = read_jobs(a.jobs)
    sap = os.path.abspath(a.sap) if os.sep in a.sap else a.sap
    logs = os.path.abspath(a.logs or a.jobs + ".logs")
    cwd = os.getcwd()
    if a.address:
        ray.init(address=a.address, log_to_driver=False)
    else:
        ray.init(num_cpus=a.cpus, include_dashboard=False, log_to_driver=False)
    cpus = int(ray.cluster_resources().get("CPU", 1))
    refs, by_ref = {}, {}
    for job in jobs:
        task = run_job.options(
            num_cpus=min(job["cpus"], cpus),
            max_retries=a.retries,
            retry_exceptions=True,
        )
        ref = task.remote(job, sap, cwd, logs, *[refs[n] for n in job["needs"]])
        refs[job["id"]] = ref
        by_ref[ref] = job["id"]
    start = time.monotonic()
    pending, finished, failed = list(by_ref), [], None
    progress(0, len(jobs), start)
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        try:
            finished.append(ray.get(ready[0]))
        except ray.exceptions.RayError as e:
            failed = e
            break
        progress(len(finished), len(jobs), start, finished[-1][0])
    if sys.stderr.isatty():
        print(file=sys.stderr)
    if failed is not None:
        cause = getattr(failed, "cause", None) or failed
        print(f"error: {cause}", file=sys.stderr)
        for ref in pending:
            ray.cancel(ref, force=True)
        sys.exit(1)
    ran = sum(1 for _, _, how in finished if how == "ran")
    wall = time.monotonic() - start
    summary = {"jobs": len(jobs), "ran": ran, "skipped": len(jobs) - ran, "seconds": round(wall, 1)}
    if ran:
        # The floor under the wall time however many CPUs there are.
        job_id, seconds, _ = max(finished, key=lambda f: f[1])
        summary["longest"] = {"id": job_id, "seconds": round(seconds, 1)}
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
