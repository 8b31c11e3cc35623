"""Compile the fused C kernel (``botevade.c``) on first use and load it with ``ctypes``.

The source ships as package data. It is compiled once per source version and compiler command with the system C
compiler (``$CC``, default ``cc``; about a second) into a shared library cached under
``$MICEBENCH_CACHE_DIR`` (default ``$XDG_CACHE_HOME/micebench`` or ``~/.cache/micebench``), named by a hash of
the source and the command, so the package directory may be read-only and an edited source never loads a stale
library. If that directory cannot be written, a per-user temporary directory is used instead.

The cache is not trusted by file name: a cache folder must belong to this user and not be writable by others;
a freshly compiled library is load-tested in a child process and cached with a ``.sha256`` checksum file; a cached
library is loaded only if its checksum matches (no compiler needed then), else it is rebuilt with one warning.
A library without the kernel's entry points raises :class:`KernelUnavailable`, so ``backend="auto"`` falls back
to the torch engine with a warning.

The flags keep IEEE float64 semantics identical to the torch engine: ``-ffp-contract=off`` (no fused
multiply-add), no ``-ffast-math``, no ``-march=native`` (the library must not depend on the CPU it was built on).
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import pathlib
import shutil
import stat
import subprocess
import sys
import tempfile
import warnings
from importlib import resources

FLAGS = ["-O3", "-std=c99", "-shared", "-fPIC", "-ffp-contract=off", "-fno-math-errno", "-pthread"]
LIBS = ["-lm"]


class KernelUnavailable(RuntimeError):
    """The C kernel cannot be built or loaded here (no compiler, compiler error, ...)."""


def source_path() -> pathlib.Path:
    return pathlib.Path(str(resources.files("cellworld") / "kernel" / "botevade.c"))


def cache_dir() -> pathlib.Path:
    """Where compiled kernels are cached (see the module docstring)."""
    override = os.environ.get("MICEBENCH_CACHE_DIR")
    if override:
        return pathlib.Path(override)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base) / "micebench"


def _usable_dir(path: pathlib.Path) -> str | None:
    """Why ``path`` cannot hold kernels (None: it can): it must be ours and not writable by anyone else, since a
    library found there is loaded into this process."""
    try:
        path.mkdir(parents=True, exist_ok=True, mode=0o700)
        st = path.stat()
        if hasattr(os, "getuid") and st.st_uid != os.getuid():
            return f"{path} is owned by another user (uid {st.st_uid})"
        if hasattr(os, "getuid") and st.st_mode & 0o022:  # sticky or not: others could still plant a file
            return f"{path} is writable by other users (mode {stat.S_IMODE(st.st_mode):o})"
        with tempfile.NamedTemporaryFile(dir=path, prefix=".probe-"):
            return None
    except OSError as err:
        return f"{path} is not writable ({err})"


def _writable_dir(path: pathlib.Path) -> pathlib.Path:
    """``path``, else the per-user temporary folder; each must pass :func:`_usable_dir`."""
    reason = _usable_dir(path)
    if reason is None:
        return path
    fallback = pathlib.Path(tempfile.gettempdir()) / f"micebench-{os.getuid() if hasattr(os, 'getuid') else 0}"
    other = _usable_dir(fallback)
    if other is not None:
        raise KernelUnavailable(f"no safe kernel cache folder: {reason}; {other}")
    if fallback.stat().st_mode & 0o077:
        fallback.chmod(0o700)
    return fallback


def compiler_command() -> list[str]:
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise KernelUnavailable(f"no C compiler found ({cc!r} is not on PATH; set $CC)")
    return [cc]


def _sha256(path: pathlib.Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _checksum_path(lib: pathlib.Path) -> pathlib.Path:
    return lib.with_name(lib.name + ".sha256")


def verify(lib: pathlib.Path) -> str | None:
    """Why the cached library ``lib`` must not be loaded (None: it may): it must be a regular file of ours whose
    SHA-256 matches the checksum file written with it (a truncated, replaced or garbage file never matches)."""
    try:
        st = lib.lstat()
        if not stat.S_ISREG(st.st_mode):
            return f"{lib} is not a regular file"
        if hasattr(os, "getuid") and st.st_uid != os.getuid():
            return f"{lib} is owned by another user"
        expected = _checksum_path(lib).read_text().strip()
    except OSError as err:
        return f"{lib} has no readable checksum file ({err.strerror or err})"
    if _sha256(lib) != expected:
        return f"{lib} does not match its checksum (truncated or replaced)"
    return None


def _load_test(path: str) -> str | None:
    """Load ``path`` in a child process (a broken library crashes the child, not this process)."""
    code = "import ctypes, sys; lib = ctypes.CDLL(sys.argv[1]); [lib.be_sizes, lib.be_step, lib.be_reset]"
    try:
        res = subprocess.run([sys.executable, "-c", code, path], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError) as err:
        return str(err)
    return None if res.returncode == 0 else (res.stderr.strip().splitlines() or [f"exit {res.returncode}"])[-1]


def _digest(text: bytes) -> str:
    cc = os.environ.get("CC", "cc")
    return hashlib.sha256(text + " ".join([cc] + FLAGS + LIBS).encode()).hexdigest()[:16]


def build(verbose: bool = False) -> pathlib.Path:
    """The library for ``botevade.c``: a verified cached one (no compiler needed), else freshly compiled,
    load-tested in a child process and cached with its checksum. A cached library that fails verification is
    rebuilt, with one warning."""
    src = source_path()
    text = src.read_bytes()
    out_dir = _writable_dir(cache_dir())
    lib = out_dir / f"botevade-{_digest(text)}.so"
    if lib.exists() or lib.is_symlink():
        problem = verify(lib)
        if problem is None:
            return lib
        _warn(f"rebuilding the C kernel: {problem}")
    cmd = compiler_command()
    # compile to a private name, test it, then rename: concurrent first uses never load a half-written library
    fd, tmp = tempfile.mkstemp(dir=out_dir, prefix=f".{lib.stem}-", suffix=".so")
    os.close(fd)
    full = cmd + FLAGS + [str(src), "-o", tmp] + LIBS
    try:
        try:
            res = subprocess.run(full, capture_output=True, text=True, timeout=120, check=False)
        except (OSError, subprocess.SubprocessError) as err:
            raise KernelUnavailable(f"running the C compiler failed: {err}") from err
        if res.returncode:
            raise KernelUnavailable(f"compiling {src.name} failed ({' '.join(full)}):\n{res.stderr[-2000:]}")
        problem = _load_test(tmp)
        if problem:
            raise KernelUnavailable(f"the freshly compiled kernel does not load: {problem}")
        if verbose:
            print(" ".join(full))
        checksum = _checksum_path(lib)
        tmp_sum = pathlib.Path(tmp + ".sha256")
        tmp_sum.write_text(_sha256(pathlib.Path(tmp)) + "\n")
        os.replace(tmp, lib)
        os.replace(tmp_sum, checksum)
    finally:
        for leftover in (tmp, tmp + ".sha256"):
            if os.path.exists(leftover):
                os.unlink(leftover)
    return lib


def _warn(message: str) -> None:
    warnings.warn(message, RuntimeWarning, stacklevel=3)


@functools.lru_cache(maxsize=1)
def load() -> ctypes.CDLL:
    """The compiled kernel library (built on first call, cached per process); raises :class:`KernelUnavailable`
    (also for a library without the kernel's entry points)."""
    path = build()
    try:
        lib = ctypes.CDLL(str(path))
        for name in ("be_sizes", "be_step", "be_reset"):
            getattr(lib, name)
    except (OSError, AttributeError) as err:
        raise KernelUnavailable(f"loading the compiled kernel {path} failed: {err}") from err
    return lib
