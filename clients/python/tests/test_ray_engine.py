"""The Ray driver's own pieces that need no cluster: a point's archive lands whole or not at
all, and never outside its directory; the binary cache refuses bytes that do not hash right.
(cli/tests/ray.rs flies the driver on a real cluster.)"""

import hashlib
import io
import os
import tarfile

import pytest

from quadhil_client import ray_engine


def archive(members):
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for name, data in members:
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return buf.getvalue()


def test_a_point_lands_whole(tmp_path):
    dest = tmp_path / "000-point"
    ray_engine._unpack(archive([("./summary.json", b"{}"), ("./traces/iteration-000.csv", b"t\n")]), str(dest))
    assert (dest / "summary.json").read_bytes() == b"{}"
    assert (dest / "traces" / "iteration-000.csv").read_bytes() == b"t\n"
    assert not (tmp_path / "000-point.partial").exists()


def test_a_member_outside_the_point_is_refused(tmp_path):
    dest = tmp_path / "inside" / "000-point"
    dest.parent.mkdir()
    with pytest.raises(tarfile.TarError):
        ray_engine._unpack(archive([("./summary.json", b"{}"), ("../escaped", b"x")]), str(dest))
    assert not dest.exists() and not (tmp_path / "inside" / "000-point.partial").exists(), "nothing half unpacked is kept"
    assert not (tmp_path / "inside" / "escaped").exists()


def test_an_absolute_member_lands_inside_the_point(tmp_path):
    dest = tmp_path / "000-point"
    absolute = tmp_path / "absolute-escape"
    ray_engine._unpack(archive([(str(absolute), b"x")]), str(dest))
    assert not absolute.exists()
    assert (dest / str(absolute).lstrip("/")).read_bytes() == b"x"


def test_the_binary_cache_refuses_bytes_that_do_not_hash(tmp_path, monkeypatch):
    monkeypatch.setattr(ray_engine.tempfile, "gettempdir", lambda: str(tmp_path))
    import ray  # scripts/test installs it: a missing Ray fails this test
    good = b"#!/bin/sh\nexit 0\n"
    sha = hashlib.sha256(good).hexdigest()
    monkeypatch.setattr(ray, "get", lambda ref: b"tampered")
    ray_engine._checked.clear()
    with pytest.raises(RuntimeError, match="does not hash"):
        ray_engine._binary([object()], sha)
    monkeypatch.setattr(ray, "get", lambda ref: good)
    path = ray_engine._binary([object()], sha)
    assert open(path, "rb").read() == good and os.access(path, os.X_OK)
    # A cached copy changed on disk is fetched again, not run.
    ray_engine._checked.clear()
    with open(path, "wb") as f:
        f.write(b"changed")
    assert open(ray_engine._binary([object()], sha), "rb").read() == good
