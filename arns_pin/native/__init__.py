"""Compiled kernels built on first use, cached per user, loaded by ctypes (issue 13).

The machinery shared by the compiled plant step (:mod:`arns_pin.sim.native`) and the compiled
ELM control law (:mod:`arns_pin.native.law`). It sits below both ``control`` and ``sim`` so
that neither imports the other.

A kernel is compiled by the C++ compiler ``$ARNS_PIN_CXX`` (default ``$CXX``, then ``c++``)
into a per-user cache keyed by its sources, the compiler and the flags (``$ARNS_PIN_CACHE``
or ``$XDG_CACHE_HOME/arns-pin``, default ``~/.cache/arns-pin``). Concurrent processes wait on
one lock file; a library is written under a temporary name and renamed, so no process loads a
half-written file; a failed build is remembered (a ``failed`` file) and not retried by every
process, unless it was stopped from outside (a signal such as the OOM killer's, memory or disk
exhausted: :data:`RESOURCE_FAILURES`), which the next process retries. ``ARNS_PIN_NATIVE=0``
turns every compiled kernel off. A kernel that cannot be built or loaded gives one logged line
(logger ``arns_pin``, once per process) and the Python code runs instead: each compiled kernel
is bit for bit its Python counterpart.

No compiler on the critical path (issue 24): a process that finds a kernel missing does not
compile it (~65 s and 2.2 GB for the two Pinocchio kernels). It starts one detached builder
(``python -m arns_pin.native build --background``, niced, in its own session, so it outlives a
short run and its memory is not the run's), runs the Python code meanwhile and says so in one
line; the next :class:`~arns_pin.sim.Plant` of the process, and every later process, picks up the
built library (:func:`refresh_pending`). One builder runs per cache at a time: it holds
``builder.lock`` for its life, and a process only starts one if it can take that lock itself
(the builder inherits it). ``ARNS_PIN_BUILD=wait`` compiles in the foreground instead (the old
behaviour; the test suite's); ``arns-pin build`` compiles every kernel up front.

The BLAS and LAPACK entry points are numpy's and scipy's own, found here and passed to the
kernels as function pointers: numpy's ILP64 ``cblas_dgemv`` (what ``matmul`` and ``dot`` call)
and scipy's ``dgesv``. A kernel that cannot find them is not used: it could not promise the
same bits.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

from ..exceptions import ArnsPinError
from ..store import user_cache_root

__all__ = ["BuildPending", "Loader", "NativeUnavailable", "build_cached", "build_mode",
           "build_one_source", "builder_running", "cache_dir", "cache_key", "compiler",
           "compiler_version", "gemv_pointer", "gesv_pointer", "numpy_blas_symbol",
           "refresh_pending", "scipy_lapack_pointer", "start_background_build"]

log = logging.getLogger("arns_pin")

#: numpy's cblas_dgemv with 64-bit integers, by the names its wheels (and distributions) use.
GEMV_NAMES = ("scipy_cblas_dgemv64_", "cblas_dgemv64_", "cblas_dgemv_64")


class NativeUnavailable(ArnsPinError, RuntimeError):
    """A compiled kernel cannot be built or loaded here (the message says why).

    Attributes:
        transient: The build was stopped from outside (a signal, e.g. the kernel's OOM
            killer, or memory exhausted): another attempt may succeed, so it is not
            remembered as a failed build.
    """

    def __init__(self, message: str, *, transient: bool = False) -> None:
        super().__init__(message)
        self.transient = transient


class BuildPending(NativeUnavailable):
    """The library is being compiled in the background (:func:`start_background_build`).

    Attributes:
        target: The library's path once built.
    """

    def __init__(self, message: str, target: Path) -> None:
        super().__init__(message, transient=True)
        self.target = target


#: Compiler output that says the build ran out of resources, not that the source is wrong.
RESOURCE_FAILURES = ("virtual memory exhausted", "out of memory", "cannot allocate memory",
                     "killed signal terminated program", "no space left on device")


def compiler() -> str:
    """The path of the C++ compiler, or :class:`NativeUnavailable` naming what was looked for."""
    name = os.environ.get("ARNS_PIN_CXX") or os.environ.get("CXX") or "c++"
    found = shutil.which(name)
    if found is None:
        raise NativeUnavailable(f"no C++ compiler {name!r} (set ARNS_PIN_CXX or CXX)")
    return found


def cache_dir() -> Path:
    """The per-user cache of built libraries: ``$ARNS_PIN_CACHE/native``, else
    ``$XDG_CACHE_HOME/arns-pin/native`` (``~/.cache`` without it)."""
    return user_cache_root() / "native"


def compiler_version(compiler_path: str) -> str:
    """What ``compiler --version`` prints (part of every cache key)."""
    return subprocess.run([compiler_path, "--version"], capture_output=True, text=True,
                          check=False).stdout


def cache_key(sources: Iterable[Path], parts: Iterable[str]) -> str:
    """A build's cache key: the sources' bytes, then ``parts`` in order (the compiler's
    version, the flags, the versions of what it links to, the platform)."""
    digest = hashlib.sha256()
    for source in sources:
        digest.update(Path(source).read_bytes())
    for part in parts:
        digest.update(part.encode())
    return digest.hexdigest()[:16]


def check(cmd: list[str], output: str, code: int) -> None:
    """:class:`NativeUnavailable` with the first error lines if a build command failed."""
    if code != 0:
        errors = [line for line in output.splitlines() if "error" in line][:3]
        # A negative code is a signal (the OOM killer sends SIGKILL): not the source's fault.
        transient = code < 0 or any(words in output.lower() for words in RESOURCE_FAILURES)
        raise NativeUnavailable(f"{Path(cmd[0]).name} failed ({code}): " + " | ".join(errors),
                                transient=transient)


#: ``ARNS_PIN_BUILD``: ``background`` (the default: a missing kernel is compiled by a detached
#: builder while the Python code runs) or ``wait`` (compiled here, blocking).
BUILD_MODES = ("background", "wait")
#: The libraries this process compiled itself (``arns-pin build`` reports built or found).
COMPILED: set[Path] = set()


def build_mode() -> str:
    """``$ARNS_PIN_BUILD`` (:data:`BUILD_MODES`); an unknown value is :class:`NativeUnavailable`."""
    mode = os.environ.get("ARNS_PIN_BUILD", "background") or "background"
    if mode not in BUILD_MODES:
        raise NativeUnavailable(f"ARNS_PIN_BUILD={mode!r}: expected background or wait")
    return mode


def build_cached(folder: Path, name: str, compile_into: Callable[[Path], None],
                 message: str) -> Path:
    """``folder / name``, compiled first by ``compile_into(partial_path)`` if the cache has
    none: here, blocking (``ARNS_PIN_BUILD=wait``; ``message`` is logged once when it
    compiles), or by the background builder (the default: :class:`BuildPending`).

    Raises:
        BuildPending: the library is being compiled in the background; the Python code runs.
        NativeUnavailable: the build failed now or before (the ``failed`` file says why).
    """
    try:
        import fcntl  # POSIX: the lock that lets concurrent processes share one build
    except ImportError as error:
        raise NativeUnavailable("no fcntl on this platform") from error
    target = folder / name
    if target.exists():
        return target
    failed = folder / "failed"
    if failed.exists():  # read without the lock: a builder writes it before it lets go
        raise NativeUnavailable(f"{failed.read_text()} (delete {folder} to retry)")
    if build_mode() == "background":
        log_path = start_background_build()
        raise BuildPending(f"being compiled in the background into {folder}, log {log_path}; "
                           "later runs use it (arns-pin build compiles it now)", target)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # another process may be building it: wait for it
        if failed.exists():  # a failed build is not retried by every process
            raise NativeUnavailable(f"{failed.read_text()} (delete {folder} to retry)")
        if not target.exists():
            log.warning(message, folder)
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                partial = Path(tmp) / name
                try:
                    compile_into(partial)
                except NativeUnavailable as error:
                    if error.transient:  # the next process tries again
                        raise NativeUnavailable(f"{error} (stopped from outside: not "
                                                "remembered, the next run retries)",
                                                transient=True) from error
                    failed.write_text(str(error))
                    raise
                os.replace(partial, target)
                COMPILED.add(target)
    return target


def build_one_source(source: Path, flags: tuple[str, ...], prefix: str, name: str,
                     message: str, libraries: tuple[str, ...] = ()) -> Path:
    """:func:`build_cached` for a kernel of one translation unit and no headers but the
    standard library's (the law, the ELM activation): ``prefix-<key>/name``, keyed by the
    source, the compiler's version, ``flags`` and the platform; ``libraries`` (``-lm``) are
    linked after the source and do not enter the key."""
    compiler_path = compiler()
    key = cache_key([source], (compiler_version(compiler_path), *flags, sys.platform))

    def compile_into(out: Path) -> None:
        cmd = [compiler_path, *flags, str(source), "-o", str(out), *libraries]
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        check(cmd, done.stdout + done.stderr, done.returncode)

    return build_cached(cache_dir() / f"{prefix}-{key}", name, compile_into, message)


# -- the background builder --------------------------------------------------------------------

BUILDER_LOCK = "builder.lock"
BUILDER_LOG = "build.log"
#: The fd of ``builder.lock`` a started builder inherits (``--lock-fd``), -1 in a process that
#: started none; a process starts at most one builder.
_STARTED: dict[str, object] = {}


def _try_lock(path: Path):
    """``path`` opened and locked (exclusive, non-blocking), or ``None`` if another holds it."""
    import fcntl

    path.parent.mkdir(parents=True, exist_ok=True)
    handle = open(path, "a")  # noqa: SIM115 - the caller keeps or closes it
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return None
    return handle


def builder_running() -> bool:
    """Whether a background builder holds this cache's ``builder.lock`` now."""
    handle = _try_lock(cache_dir() / BUILDER_LOCK)
    if handle is None:
        return True
    handle.close()  # closing the only descriptor releases the lock
    return False


def start_background_build() -> Path:
    """Start the detached builder of every kernel, unless one runs (or this process started
    one); the path of its log. Only a process that takes ``builder.lock`` starts it, and the
    builder inherits that lock: two processes never start two builders."""
    folder = cache_dir()
    log_path = folder / BUILDER_LOG
    if _STARTED:
        return log_path
    handle = _try_lock(folder / BUILDER_LOCK)
    _STARTED["log"] = log_path
    if handle is None:  # a builder runs: it builds this kernel too
        return log_path
    try:
        with open(log_path, "ab") as out:
            # sh puts the builder in the background and exits: the builder is init's child (no
            # zombie here) in its own session (Ctrl-C of this run does not reach it).
            subprocess.Popen(
                ["sh", "-c", 'exec "$@" </dev/null &', "sh", sys.executable, "-m",
                 "arns_pin.native", "build", "--background", "--lock-fd", str(handle.fileno())],
                stdout=out, stderr=subprocess.STDOUT, pass_fds=(handle.fileno(),),
                start_new_session=True, env={**os.environ, "ARNS_PIN_BUILD": "wait"}).wait()
    finally:
        handle.close()  # the builder holds its own copy of the locked descriptor
    return log_path


def hold_builder_lock(lock_fd: int | None):
    """In the builder: the inherited locked descriptor, or ``builder.lock`` taken (blocking:
    ``arns-pin build`` waits for a builder that runs, then finds its libraries)."""
    import fcntl

    if lock_fd is not None:
        return os.fdopen(lock_fd, "a")
    path = cache_dir() / BUILDER_LOCK
    path.parent.mkdir(parents=True, exist_ok=True)
    handle = open(path, "a")  # noqa: SIM115 - held for the builder's life
    fcntl.flock(handle, fcntl.LOCK_EX)
    return handle


#: Every loader of this process (for :func:`refresh_pending`).
_LOADERS: list[Loader] = []


def refresh_pending() -> None:
    """Let the loaders waiting for a background build load again if it has ended (built or
    failed), so the next plant, law or plan of this process uses the library. Called where a
    simulation starts (:class:`~arns_pin.sim.Plant`), never within one."""
    for loader in _LOADERS:
        loader.refresh()


def numpy_blas_symbol(names: Iterable[str], library_file: str | None = None) -> int:
    """Address of the first of ``names`` in numpy's own BLAS (its ILP64 OpenBLAS, what
    ``matmul`` and ``dot`` call), or 0 if it has none of them. ``library_file``: the numpy
    extension whose links are searched (default ``_multiarray_umath``; ``np.linalg``'s
    ``_umath_linalg`` for its LAPACK)."""
    if library_file is None:
        try:
            from numpy._core import _multiarray_umath
        except ImportError:  # numpy < 2
            from numpy.core import _multiarray_umath
        library_file = _multiarray_umath.__file__
    library = ctypes.CDLL(library_file)  # dlsym searches the libraries it links too
    for name in names:
        try:
            return ctypes.cast(getattr(library, name), ctypes.c_void_p).value or 0
        except AttributeError:
            continue
    return 0


def scipy_lapack_pointer(routine: str) -> int:
    """Address of scipy's LAPACK ``routine`` (that of ``scipy.linalg.lapack.<routine>``)."""
    from scipy.linalg import cython_lapack

    capsule = ctypes.py_object(cython_lapack.__pyx_capi__[routine])
    api = ctypes.pythonapi
    api.PyCapsule_GetName.restype = ctypes.c_char_p
    api.PyCapsule_GetName.argtypes = [ctypes.py_object]
    api.PyCapsule_GetPointer.restype = ctypes.c_void_p
    api.PyCapsule_GetPointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    return api.PyCapsule_GetPointer(capsule, api.PyCapsule_GetName(capsule))


def gemv_pointer() -> int:
    """Address of numpy's own ``cblas_dgemv`` (ILP64): the BLAS of ``matmul`` and ``dot``."""
    address = numpy_blas_symbol(GEMV_NAMES)
    if not address:
        raise NativeUnavailable(f"numpy's BLAS has none of {', '.join(GEMV_NAMES)}")
    return address


def gesv_pointer() -> int:
    """Address of scipy's LAPACK ``dgesv`` (that of ``scipy.linalg.lapack.dgesv``)."""
    return scipy_lapack_pointer("dgesv")


#: What a failed load may raise: kept as the reason, never propagated.
LOAD_ERRORS = (NativeUnavailable, OSError, ImportError, KeyError, AttributeError)


class Loader:
    """The outcome, for this process, of loading one compiled kernel.

    Args:
        what: Its name in the logged line ("plant step", "control law").
        open_library: Builds (if needed) and loads it; raises one of :data:`LOAD_ERRORS`.
    """

    def __init__(self, what: str, open_library: Callable[[], object]) -> None:
        self.what = what
        self.open_library = open_library
        self.state: dict[str, object] = {}
        #: The checks of the library's bits against its Python twin (:meth:`register_check`).
        self.checks: list[Callable[[object], None]] = []
        _LOADERS.append(self)

    def register_check(self, kernel_check: Callable[[object], None]) -> None:
        """Run ``kernel_check(library)`` (raising :class:`NativeUnavailable` on a difference
        from the Python twin) before the library is used: at load, or now if it is loaded
        already (a failure then turns the library off for the process, with one logged line)."""
        self.checks.append(kernel_check)
        library = self.state.get("library")
        if library is not None:
            try:
                kernel_check(library)
            except NativeUnavailable as error:
                self.refuse(str(error))

    def _open_checked(self):
        library = self.open_library()
        for run_check in list(self.checks):  # raises NativeUnavailable: load() logs it
            run_check(library)
        return library

    def load(self):
        """The loaded library, or ``None`` (and one logged line) if it cannot be used here."""
        state = self.state
        if "library" not in state:
            if os.environ.get("ARNS_PIN_NATIVE", "1") == "0":
                state.update(library=None, reason="turned off by ARNS_PIN_NATIVE=0")
            else:
                try:
                    state.update(library=self._open_checked(), reason="")
                except BuildPending as pending:
                    self._wait_for(pending)
                except LOAD_ERRORS as error:
                    self.refuse(str(error))
        return state["library"]

    def _wait_for(self, pending: BuildPending) -> None:
        """The Python code until the background build ends; one line for all kernels of the
        process (the first one found missing)."""
        announced = self.state.get("announced") or any(
            loader.state.get("pending") is not None for loader in _LOADERS)
        self.state.update(library=None, reason=str(pending), pending=pending.target)
        if not announced:
            log.warning("arns-pin: the Python %s is used (bit for bit the same) while the "
                        "compiled kernels are %s", self.what, pending)

    def refuse(self, reason: str) -> None:
        """Mark the library unusable for this process, with one logged line (a failed load,
        or a failed check of its bits against the Python code)."""
        self.state.update(library=None, reason=reason)
        log.warning("arns-pin: the Python %s is used (%s)", self.what, reason)

    def refresh(self) -> None:
        """If this loader waits for a background build that has ended (built or failed), let
        it load again (:func:`refresh_pending`, for this kernel only)."""
        pending = self.state.get("pending")
        if pending is None:
            return
        done = pending.exists() or (pending.parent / "failed").exists()
        if done or not builder_running():
            self.state.clear()
            self.state["announced"] = True  # the first line was said: no second one

    def status(self) -> str:
        """``"native: <library path>"`` or ``"python: <why>"`` (loads the library if needed)."""
        library = self.load()
        return f"python: {self.reason()}" if library is None else f"native: {library.path}"

    def reason(self) -> str:
        """Why the Python code runs (after :meth:`load`), or ``""``."""
        return str(self.state.get("reason", ""))

    def reset(self) -> None:
        """Forget this process's outcome (tests change the environment and load again)."""
        self.state.clear()

    @contextlib.contextmanager
    def disabled(self, reason: str):
        """Inside, :meth:`load` gives ``None`` (the outcome is kept and restored after)."""
        saved = dict(self.state)
        self.state.update(library=None, reason=reason)
        try:
            yield
        finally:
            self.state.clear()
            self.state.update(saved)
