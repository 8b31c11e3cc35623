"""Building and caching the C kernel (cellworld/kernel/build.py)."""
import ctypes
import shutil

from cellworld.kernel import build


def test_build_caches_by_source_hash(monkeypatch, tmp_path):
    cache = tmp_path / "cache"
    monkeypatch.setenv("MICEBENCH_CACHE_DIR", str(cache))
    lib = build.build()
    assert lib.parent == cache and lib.is_file()
    mtime = lib.stat().st_mtime_ns
    assert build.build() == lib and lib.stat().st_mtime_ns == mtime  # cached: not rebuilt
    # an edited source gets its own library; the package directory itself is never written
    src_dir = tmp_path / "pkg"
    src_dir.mkdir()
    edited = src_dir / "botevade.c"
    edited.write_text(build.source_path().read_text() + "\n/* edited */\n")
    monkeypatch.setattr(build, "source_path", lambda: edited)
    other = build.build()
    assert other != lib and other.is_file()
    assert sorted(p.name for p in src_dir.iterdir()) == ["botevade.c"]
    assert ctypes.CDLL(str(other)).be_sizes is not None
    assert not list(cache.glob(".botevade-*"))  # no temporary files left


def test_unwritable_cache_dir_falls_back_to_a_temporary_dir(monkeypatch, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("MICEBENCH_CACHE_DIR", str(blocker / "cache"))
    lib = build.build()
    assert lib.is_file() and not str(lib).startswith(str(blocker))


def test_default_cache_dir_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.delenv("MICEBENCH_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert build.cache_dir() == tmp_path / "micebench"


def test_source_ships_with_the_package():
    assert build.source_path().is_file()
    assert shutil.which("cc") is None or build.compiler_command()


# ---------------------------------------------------------------------------------------------- untrusted cache
import os  # noqa: E402
import subprocess  # noqa: E402
import warnings  # noqa: E402

import pytest  # noqa: E402

from cellworld import BotEvadeEnv  # noqa: E402
from cellworld.kernel import KernelUnavailable  # noqa: E402


@pytest.fixture
def cache(monkeypatch, tmp_path):
    """A private kernel cache with one built library; the per-process library is reloaded around the test."""
    if shutil.which("cc") is None:
        pytest.skip("needs a C compiler")
    monkeypatch.setenv("MICEBENCH_CACHE_DIR", str(tmp_path / "cache"))
    build.load.cache_clear()
    yield build.build()
    build.load.cache_clear()


def _damage(lib, data: bytes):
    """Replace ``lib`` by a new file holding ``data`` (never in place: the old file may be mapped by this
    process, and truncating a mapped library is a Bus error)."""
    tmp = lib.with_name(lib.name + ".damaged")
    tmp.write_bytes(data)
    os.replace(tmp, lib)


def _rebuilt_with_one_warning(lib, match):
    with pytest.warns(RuntimeWarning, match=match) as record:
        assert build.build() == lib
    assert len([w for w in record if "rebuilding" in str(w.message)]) == 1
    assert build.verify(lib) is None
    assert ctypes.CDLL(str(lib)).be_sizes is not None


def test_truncated_cached_library_is_rebuilt(cache):
    _damage(cache, cache.read_bytes()[:4096])  # loading this would be a Bus error
    _rebuilt_with_one_warning(cache, "does not match its checksum")


def test_garbage_or_unchecked_cached_library_is_rebuilt(cache):
    _damage(cache, b"\x7fELF garbage")
    _rebuilt_with_one_warning(cache, "checksum")
    build._checksum_path(cache).unlink()  # e.g. a library cached by an older version
    _rebuilt_with_one_warning(cache, "no readable checksum")


def test_foreign_library_falls_back_to_torch_with_a_warning(cache, tmp_path):
    foreign = tmp_path / "foreign.c"
    foreign.write_text("int something_else(void) { return 1; }\n")
    subprocess.run(["cc", "-shared", "-fPIC", str(foreign), "-o", str(tmp_path / "foreign.so")], check=True)
    _damage(cache, (tmp_path / "foreign.so").read_bytes())
    build._checksum_path(cache).write_text(build._sha256(cache))  # passes the checksum: only the symbols differ
    build.load.cache_clear()
    with pytest.raises(KernelUnavailable, match="be_sizes"):
        build.load()
    with pytest.warns(RuntimeWarning, match="torch engine"):
        env = BotEvadeEnv(num_envs=1, backend="auto")
    assert env.engine.backend == "torch"


def test_cached_library_is_used_without_a_compiler(cache, monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))  # no cc on PATH
    with pytest.raises(KernelUnavailable, match="no C compiler"):
        build.compiler_command()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert build.build() == cache
        assert BotEvadeEnv(num_envs=1).engine.backend == "c"
    _damage(cache, b"broken")
    with pytest.warns(RuntimeWarning, match="rebuilding"), pytest.raises(KernelUnavailable, match="no C compiler"):
        build.build()


@pytest.mark.parametrize("mode", [0o777, 0o1777, 0o1773])  # sticky or not: another user could plant a library
def test_cache_folder_writable_by_others_is_refused(cache, monkeypatch, tmp_path, mode):
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(mode)
    monkeypatch.setenv("MICEBENCH_CACHE_DIR", str(shared))
    monkeypatch.setattr(build.tempfile, "gettempdir", lambda: str(tmp_path / "tmp"))
    lib = build.build()
    assert lib.parent == tmp_path / "tmp" / f"micebench-{os.getuid()}" and not list(shared.iterdir())
    assert lib.parent.stat().st_mode & 0o077 == 0
    lib.parent.chmod(mode)  # the per-user fallback folder made writable by others: refused too
    with pytest.raises(KernelUnavailable, match="writable by other users"):
        build.build()


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="needs root to chown")
def test_cache_folder_owned_by_another_user_is_refused(cache, monkeypatch, tmp_path):
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    os.chown(theirs, 12345, 12345)
    monkeypatch.setenv("MICEBENCH_CACHE_DIR", str(theirs))
    monkeypatch.setattr(build.tempfile, "gettempdir", lambda: str(tmp_path / "tmp"))
    assert build.build().parent != theirs
    fallback = tmp_path / "tmp" / f"micebench-{os.getuid()}"
    os.chown(fallback, 12345, 12345)
    with pytest.raises(KernelUnavailable, match="owned by another user"):
        build.build()
