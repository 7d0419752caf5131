"""The Dask side of `usdstereo farm`: runs the chunks of a shot on a cluster.

Run by the Rust tool with the project's virtualenv. It reads one JSON request
on stdin:

    {"tasks": [{"name": "1001:1024", "argv": [...], "partial": PATH}, ...],
     "scheduler": "tcp://host:8786" | null,   # null: start a local cluster
     "workers": N,            # local cluster only
     "retries": N,            # per chunk, on top of Dask's rescheduling
     "timeout": SECONDS | null,
     "wait_workers": N,       # wait for N workers before submitting
     "progress": bool}        # a progress line on stderr

Each task runs its `argv` (`usdstereo annotate ... --partial PATH`) as a
subprocess on a worker; a chunk whose command fails is retried `retries`
times (Dask's `retries=`), and a chunk whose worker dies is rescheduled by
the scheduler on another worker. Partials are written atomically and a
chunk's file name is fixed, so a chunk that runs twice leaves one file.

The answer is one JSON line on stdout: `{"ok": true, "workers", "seconds",
"workers_used", "chunks": [{"name", "seconds", "worker"}]}` or `{"ok": false,
"error": ONE_LINE}`. Nothing else is printed on stdout; Dask's own logging
is silenced below the error level, and a Python traceback never reaches the
user.
"""
import json
import logging
import os
import sys
import time
import uuid

import workers  # beside this file: the bridge's process count


def answer(obj):
    sys.__stdout__.write(json.dumps(obj) + "\n")
    sys.__stdout__.flush()


class FarmError(Exception):
    pass


def run_chunk(argv, partial, env_extra):
    """The task: runs one chunk on a worker. Raises (so Dask retries) when
    the command fails or writes no partial."""
    import os as _os
    import socket as _socket
    import subprocess as _subprocess
    import time as _time

    t0 = _time.time()
    env = dict(_os.environ)
    env.update(env_extra or {})
    try:
        p = _subprocess.run(argv, stdin=_subprocess.DEVNULL, stdout=_subprocess.PIPE, stderr=_subprocess.PIPE,
                            env=env, text=True, errors="replace")
    except OSError as e:
        raise RuntimeError(f"cannot run {argv[0]} on {_socket.gethostname()}: {e.strerror or e}")
    if p.returncode != 0:
        lines = [l.strip() for l in (p.stderr or "").splitlines() if l.strip()]
        why = lines[-1] if lines else "no message"
        why = why[len("usdstereo: error: "):] if why.startswith("usdstereo: error: ") else why
        raise RuntimeError(f"{why} (on {_socket.gethostname()}, exit code {p.returncode})")
    if not _os.path.isfile(partial):
        raise RuntimeError(f"{argv[0]} exited 0 but wrote no {partial}")
    try:
        from distributed import get_worker
        worker = get_worker().address
    except Exception:
        worker = f"{_socket.gethostname()}:{_os.getpid()}"
    return {"seconds": _time.time() - t0, "worker": worker}


class Progress:
    """One line on stderr, rewritten in place twice a second (only when
    enabled: on a terminal and without --quiet)."""

    def __init__(self, total, enabled):
        import threading
        self.total, self.enabled = total, enabled
        self.t0 = time.time()
        self.done = self.failed = self.workers = 0
        self.last = ""
        self.lock = threading.Lock()
        self.stop = threading.Event()
        if enabled:
            threading.Thread(target=self._tick, daemon=True).start()

    def _tick(self):
        while not self.stop.wait(0.5):
            self._render()

    def _render(self):
        with self.lock:
            if not self.enabled or self.stop.is_set() and self.last.endswith("\n"):
                return
            width = 24
            filled = int(width * self.done / max(self.total, 1))
            bar = "#" * filled + "-" * (width - filled)
            workers = f"{self.workers} worker{'' if self.workers == 1 else 's'}"
            text = f"usdstereo farm: [{bar}] {self.done}/{self.total} chunks, {workers}, {time.time() - self.t0:.0f} s"
            if self.failed:
                text += f", {self.failed} failed"
            if text != self.last:
                sys.stderr.write("\r" + text)
                sys.stderr.flush()
                self.last = text

    def show(self, done, workers, failed=0):
        self.done, self.workers, self.failed = done, workers, failed
        self._render()

    def close(self):
        self.stop.set()
        with self.lock:
            if self.enabled and self.last and not self.last.endswith("\n"):
                sys.stderr.write("\n")
                sys.stderr.flush()
                self.last += "\n"


def quiet_dask():
    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "critical")
    for name in ("distributed", "distributed.client", "distributed.scheduler", "distributed.worker",
                 "distributed.nanny", "distributed.core", "distributed.comm", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def count_workers(client):
    try:
        return len(client.scheduler_info(n_workers=-1)["workers"])
    except TypeError:
        return len(client.scheduler_info()["workers"])
    except Exception:
        return 0


def run(request):
    quiet_dask()
    try:
        import dask
        from distributed import Client, LocalCluster, as_completed
    except ImportError as e:
        raise FarmError(f"the Dask 'distributed' package is missing from {sys.prefix} ({e}); run `make setup`")
    dask.config.set({"logging.distributed": "critical", "distributed.admin.tick.limit": "30s"})
    tasks = request["tasks"]
    retries = int(request.get("retries", 2))
    timeout = request.get("timeout")
    deadline = None if timeout is None else time.time() + float(timeout)
    address = request.get("scheduler")
    cluster = None
    env_extra = {}
    t0 = time.time()
    try:
        if address:
            try:
                client = Client(address, timeout="15s", set_as_default=False)
            except (OSError, TimeoutError) as e:
                raise FarmError(f"cannot reach the Dask scheduler at {address}: {e}")
        else:
            n = max(1, int(request.get("workers", 1)))
            # Chunks run as subprocesses, so threads are enough; each chunk's
            # detection gets an equal share of this machine's cores.
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=False,
                                   dashboard_address=None, silence_logs=logging.CRITICAL)
            client = Client(cluster, set_as_default=False)
            if n > 1:
                share = str(max(1, (os.cpu_count() or 1) // n))
                env_extra["RAYON_NUM_THREADS"] = share
                # The chunk's bridge reads with as many processes (workers.py).
                env_extra[workers.PROCESSES_VARIABLE] = share
        with client:
            wait_for = int(request.get("wait_workers") or 0)
            if wait_for > 0:
                try:
                    client.wait_for_workers(wait_for, timeout=None if deadline is None else max(1.0, deadline - time.time()))
                except (TimeoutError, OSError):
                    raise FarmError(f"fewer than {wait_for} workers joined {address or 'the local cluster'} in time")
            progress = Progress(len(tasks), bool(request.get("progress")))
            run_id = uuid.uuid4().hex[:8]
            futures = {}
            for t in tasks:
                f = client.submit(run_chunk, t["argv"], t["partial"], env_extra, key=f"usdstereo-{t['name']}-{run_id}",
                                  retries=retries, pure=False)
                futures[f] = t
            done, failures, chunks = 0, [], []
            most = count_workers(client)
            progress.show(0, most)
            remaining = None if deadline is None else max(0.1, deadline - time.time())
            try:
                for f in as_completed(list(futures), loop=client.loop, timeout=remaining):
                    t = futures[f]
                    if f.status == "finished":
                        r = f.result()
                        r["name"] = t["name"]
                        chunks.append(r)
                    else:
                        failures.append((t, f.exception()))
                    done += 1
                    now = count_workers(client)
                    most = max(most, now)
                    progress.show(done, now, len(failures))
            except TimeoutError:
                progress.close()
                for f in futures:
                    f.cancel()
                raise FarmError(f"the chunks had not all run after {timeout} s ({done} of {len(tasks)} done); "
                                "the partials written so far are kept")
            progress.close()
            if failures:
                t, e = failures[0]
                more = len(failures) - 1
                more = f" (and {more} more chunk{'s' if more > 1 else ''} failed)" if more else ""
                raise FarmError(f"chunk {t['name']} failed after {retries + 1} tries: {describe(e)}{more}")
            return {"ok": True, "workers": most, "workers_used": len({c["worker"] for c in chunks}),
                    "seconds": time.time() - t0,
                    "chunks": sorted(chunks, key=lambda c: c["name"])}
    finally:
        if cluster is not None:
            cluster.close()


def describe(e):
    name = type(e).__name__
    text = " ".join(str(e).split())
    if name == "KilledWorker":
        return "every worker that ran it died"
    return text or name


def main():
    # Only the answer goes to stdout.
    sys.stdout = sys.stderr
    try:
        request = json.loads(sys.stdin.read())
    except ValueError as e:
        answer({"ok": False, "error": f"the farm driver got a bad request: {e}"})
        return 2
    try:
        answer(run(request))
        return 0
    except FarmError as e:
        answer({"ok": False, "error": str(e)})
    except KeyboardInterrupt:
        answer({"ok": False, "error": "interrupted"})
    except Exception as e:  # a bug here must still be one line for the user
        import traceback
        if os.environ.get("USDSTEREO_FARM_DEBUG"):
            traceback.print_exc(file=sys.stderr)
        answer({"ok": False, "error": f"internal farm driver error: {type(e).__name__}: {' '.join(str(e).split())}"})
    return 2


if __name__ == "__main__":
    sys.exit(main())
