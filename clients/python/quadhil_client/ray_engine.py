"""The Ray engine of `quadhil sweep --engine ray` and `quadhil run A B ... --engine ray`.

quadhil plans the campaign (every point's resolved scenario, checked) and calls this driver:

    python3 -m quadhil_client.ray_engine --manifest DIR/ray-points.json --owner PID

Each point becomes one Ray task on some worker of an existing cluster. The task runs the very
quadhil binary that planned the campaign (it travels once through Ray's object store and is
cached on each node under its SHA-256, checked before use, so no shared file system is needed),
`quadhil run` of the point's scenario in a temporary directory on the worker, and returns that run
directory as a tar archive, which the driver unpacks where a local sweep would have written it.
quadhil then verifies what came back (digest chain, checkpoint, traces) before it tables it.

A worker that dies mid-task (killed, its node lost) is Ray's to handle: the task is retried
(`max_retries`) on any worker, from the start of the point, so it gives the same digest.

Events go to stdout, one JSON object per line, for quadhil to read:
    {"event": "started", "cluster_cpus": N, "nodes": N, "binary_sha256": "..."}
    {"event": "point", "index": i, "exit": code | null, "node": "10.0.0.2", "worker": pid, "error": "..." | null}

The driver ends with its owner: it asks the kernel for SIGTERM when quadhil dies, and on
SIGTERM or SIGINT it cancels every task (their quadhil runs end with their Ray workers) and exits
with 143 or 130. Workers need only Ray and Python: the task's code travels by value.
"""

import argparse
import ctypes
import hashlib
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tarfile
import tempfile
import threading

# The longest tail of a failed run's stderr a point's event carries.
STDERR_TAIL = 4000
# Ray retries a task whose worker died this many times before the point is failed.
MAX_RETRIES = 3
PR_SET_PDEATHSIG = 1
# How long the cluster's head may take to answer [s].
CONNECT_TIMEOUT = 10


# The tasks under way (reference -> point), for the stop to cancel.
_pending = {}
_pending_lock = threading.Lock()
# Set once a stop began: the tasks it cancels are not run, not failed.
_stopping = threading.Event()


def _stop(code):
    """Ends the campaign now: every task cancelled (its Ray worker ends, and with it the
    worker's quadhil run), then the driver. Runs on the signal thread, whatever the main thread
    is blocked in (connecting, waiting)."""
    _stopping.set()
    try:
        import ray

        with _pending_lock:
            refs = list(_pending)
        for ref in refs:
            ray.cancel(ref, force=True)
    except Exception:  # noqa: BLE001 - stopping must end the driver whatever Ray says
        pass
    sys.stderr.flush()
    os._exit(code)


def _wait_signals():
    """SIGINT and SIGTERM (blocked in every other thread) end the campaign."""
    sig = signal.sigwait({signal.SIGINT, signal.SIGTERM})
    _stop(130 if sig == signal.SIGINT else 143)


def _die_with_parent(sig=signal.SIGTERM):
    """The calling process gets `sig` when its parent dies (Linux; elsewhere nothing)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _sha256_file(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# The binaries this worker process has checked: SHA-256 -> path.
_checked = {}


def _binary(holder, sha256):
    """The campaign's quadhil on this node: from the node's cache if it hashes right, else
    fetched from the object store (`holder` is a list around the reference, so Ray does not
    fetch it for every task), checked, and cached for the node's next tasks."""
    import ray

    if sha256 in _checked:
        return _checked[sha256]
    cache = os.path.join(tempfile.gettempdir(), "quadhil-ray-%d" % os.getuid(), sha256)
    os.makedirs(cache, mode=0o700, exist_ok=True)
    path = os.path.join(cache, "quadhil")
    if not (os.path.isfile(path) and _sha256_file(path) == sha256):
        data = ray.get(holder[0])
        if hashlib.sha256(data).hexdigest() != sha256:
            raise RuntimeError("the quadhil binary from the object store does not hash to %s" % sha256)
        part = "%s.%d" % (path, os.getpid())
        with open(part, "wb") as f:
            f.write(data)
        os.chmod(part, 0o700)
        os.replace(part, path)
    _checked[sha256] = path
    return path


def fly(point, holder, sha256):
    """One point on this worker: `quadhil run` of its scenario, its run directory archived."""
    import ray

    exe = _binary(holder, sha256)
    with tempfile.TemporaryDirectory(prefix="quadhil-point-") as tmp:
        scenario = os.path.join(tmp, "scenario.toml")
        with open(scenario, "w", encoding="utf-8") as f:
            f.write(point["scenario"])
        out = os.path.join(tmp, "run")
        command = [exe, "run", scenario, "--out", out, "--quiet", "--session", point["session"], *point["flags"]]
        # The run ends with this worker: a killed worker leaves no run flying on its node.
        done = subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, preexec_fn=_die_with_parent)
        archive = io.BytesIO()
        if os.path.isdir(out):
            with tarfile.open(fileobj=archive, mode="w:gz", compresslevel=1) as tar:
                tar.add(out, arcname=".")
        code = done.returncode if done.returncode >= 0 else 128 - done.returncode
        return {
            "exit": code,
            "stderr": done.stderr[-STDERR_TAIL:].decode("utf-8", "replace"),
            "archive": archive.getvalue(),
            "node": ray.util.get_node_ip_address(),
            "worker": os.getpid(),
        }


def _unpack(archive, dest):
    """The point's run directory at `dest`, whole or not at all (unpacked beside it, then
    renamed); members that would land outside it are refused by tarfile's data filter."""
    part = dest + ".partial"
    shutil.rmtree(part, ignore_errors=True)
    os.makedirs(part)
    try:
        with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
            tar.extractall(part, filter="data")
    except BaseException:
        shutil.rmtree(part, ignore_errors=True)
        raise
    if os.path.exists(dest):
        shutil.rmtree(dest)
    os.replace(part, dest)


# The events' stream: stdout as the driver found it. Everything else that would go to stdout
# (Ray's own messages, such as a dead worker's) goes to stderr instead (`main`).
_events = None


def _emit(event):
    _events.write(json.dumps(event) + "\n")
    _events.flush()


def _watch_lifeline():
    """quadhil's end of stdin: a byte (the signal that stopped it) or its close (quadhil gone)
    stops the campaign, as a signal to this process would."""
    why = sys.stdin.buffer.read(1)
    os.kill(os.getpid(), signal.SIGINT if why == bytes([signal.SIGINT]) else signal.SIGTERM)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python3 -m quadhil_client.ray_engine", description=__doc__.split("\n\n")[0])
    parser.add_argument("--manifest", required=True, help="the campaign quadhil planned (JSON)")
    parser.add_argument("--owner", type=int, help="quadhil's pid: the driver ends if it is gone")
    args = parser.parse_args(argv)
    global _events
    _events = os.fdopen(os.dup(1), "w", encoding="utf-8")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    _die_with_parent()
    if args.owner is not None and os.getppid() != args.owner:
        return 143  # the owner died before the request above was made
    # Before any other thread starts (Ray's inherit the mask): only the signal thread gets them.
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    threading.Thread(target=_wait_signals, daemon=True).start()
    if args.owner is not None:
        threading.Thread(target=_watch_lifeline, daemon=True).start()
    with open(args.manifest, encoding="utf-8") as f:
        manifest = json.load(f)
    try:
        import ray
        import ray.cloudpickle
    except ImportError as e:
        sys.stderr.write("quadhil ray engine: Ray is not installed here (%s): pip install \"quadhil_client[ray]\"\n" % e)
        return 2
    pending = _pending
    address = manifest.get("address")
    if address:
        # An address nobody answers at would have Ray retry for minutes: refused at once.
        host, _, port = address.rpartition(":")
        try:
            socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)), timeout=CONNECT_TIMEOUT).close()
        except (OSError, ValueError) as e:
            sys.stderr.write("quadhil ray engine: no Ray cluster at %s: %s\n" % (address, e))
            return 3
    try:
        try:
            ray.init(address=manifest.get("address") or "auto", logging_level="ERROR", log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as e:
            sys.stderr.write("quadhil ray engine: no Ray cluster at %s: %s\n" % (manifest.get("address") or "auto (RAY_ADDRESS, or this machine's)", e))
            return 3
        # The task's code goes by value: a worker needs Ray, not this package.
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
        with open(manifest["binary"], "rb") as f:
            data = f.read()
        sha256 = hashlib.sha256(data).hexdigest()
        holder = [ray.put(data)]
        del data
        task = ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False)(fly)
        _emit({"event": "started", "cluster_cpus": ray.cluster_resources().get("CPU", 0), "nodes": len([n for n in ray.nodes() if n.get("Alive")]), "binary_sha256": sha256})
        for point in manifest["points"]:
            ref = task.remote(point, holder, sha256)
            with _pending_lock:
                pending[ref] = point
        while pending:
            # A timeout, so that a signal's handler runs between waits.
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for ref in ready:
                with _pending_lock:
                    point = pending.pop(ref)
                event = {"event": "point", "index": point["index"], "exit": None, "node": None, "worker": None, "error": None}
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as e:
                    if _stopping.is_set():
                        continue
                    event["error"] = "the Ray task failed after %d retries: %s" % (MAX_RETRIES, str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__)
                    _emit(event)
                    continue
                event["exit"], event["node"], event["worker"] = result["exit"], result["node"], result["worker"]
                if result["exit"] != 0:
                    event["error"] = result["stderr"].strip() or None
                if result["archive"]:
                    try:
                        _unpack(result["archive"], point["dir"])
                    except (OSError, tarfile.TarError) as e:
                        event["error"] = "cannot unpack the point's run directory into %s: %s" % (point["dir"], e)
                _emit(event)
        return 0
    finally:
        try:
            ray.shutdown()
        except Exception:  # noqa: BLE001 - a driver stopping must not fail on Ray's own teardown
            pass


if __name__ == "__main__":
    code = main()
    if _events is not None:
        _events.flush()
    sys.stderr.flush()
    # Not sys.exit: the lifeline's thread is blocked reading stdin, and the interpreter's
    # shutdown would abort on it.
    os._exit(code)
