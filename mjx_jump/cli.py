"""Checks shared by the command-line tools: output paths, finite numbers, and SIGINT/SIGTERM as a clean stop."""
from __future__ import annotations

import argparse
import math
import os
import signal
import tempfile
import sys
import threading

from mjx_jump.config import ConfigError


# --------------------------------------------------------------------------------------------- output paths
def _probe_writable(directory: str, flag: str, path: str) -> None:
    """Create and delete a file in `directory`: the only test that holds for root, ACLs and read-only mounts."""
    try:
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".write_probe_"):
            pass
    except OSError as e:
        raise ConfigError(f"{flag} {path!r}: cannot write in {directory!r} ({e.strerror or e})") from None


def _existing_ancestor(path: str) -> str:
    d = path
    while not os.path.exists(d):
        parent = os.path.dirname(d)
        if parent == d:
            break
        d = parent
    return d


def writable_dir(path: str, flag: str = "--out") -> str:
    """`path` as an absolute path, after checking that it is (or can be created as) a directory this process can
    write in; raises ConfigError naming `flag` otherwise. Creates nothing: the nearest existing ancestor is probed
    when `path` does not exist yet."""
    path = os.path.abspath(path)
    if os.path.exists(path) and not os.path.isdir(path):
        raise ConfigError(f"{flag} {path!r} is a file, not a directory")
    base = _existing_ancestor(path)
    if not os.path.isdir(base):
        raise ConfigError(f"{flag} {path!r}: {base!r} is a file, not a directory")
    _probe_writable(base, flag, path)
    return path


def writable_file(path: str, flag: str = "--out", suffixes: tuple[str, ...] | None = None) -> str:
    """`path` as an absolute path, after checking that it names a file (not a directory), ends in one of
    `suffixes` (if given, case-insensitive) and can be written; raises ConfigError naming `flag` otherwise."""
    apath = os.path.abspath(path)
    if os.path.isdir(apath) or path.endswith(os.sep):
        raise ConfigError(f"{flag} {path!r} is a directory; give a file name"
                          + (f" ending in {' or '.join(suffixes)}" if suffixes else ""))
    if suffixes is not None and os.path.splitext(apath)[1].lower() not in suffixes:
        raise ConfigError(f"{flag} {path!r}: unsupported extension {os.path.splitext(apath)[1]!r} "
                          f"(use {' or '.join(suffixes)})")
    writable_dir(os.path.dirname(apath), flag)
    if os.path.exists(apath) and not os.access(apath, os.W_OK):
        raise ConfigError(f"{flag} {path!r}: the file exists and is read-only")
    return apath


# --------------------------------------------------------------------------------------------- numbers
def finite_float(text: str) -> float:
    """argparse `type=`: a float that is not NaN or infinite."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number")
    return x


def named_sets(text: str, flag: str) -> tuple[str, list[str]]:
    """'NAME:FIELD=VALUE,FIELD=VALUE' (a named variant of the --set overrides; 'NAME:' for none) -> (NAME, the
    FIELD=VALUE items), split on commas outside parentheses so that tuple values stay whole."""
    name, sep, rest = text.partition(":")
    if not sep or not name:
        raise SystemExit(f"{flag} {text!r}: expected NAME:FIELD=VALUE[,FIELD=VALUE...] (or NAME: for none)")
    items, depth, cur = [], 0, ""
    for ch in rest:
        depth += (ch == "(") - (ch == ")")
        if ch == "," and depth == 0:
            items.append(cur)
            cur = ""
        else:
            cur += ch
    return name, [i for i in items + [cur] if i]


# --------------------------------------------------------------------------------------------- signals
class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived; `exit_code` is the shell's convention for it (128 + signal number). A
    BaseException, as KeyboardInterrupt, so that no `except Exception` on the way up can swallow it."""

    def __init__(self, signum: int, detail: str = ""):
        self.signum, self.detail = signum, detail
        self.name = signal.Signals(signum).name
        self.exit_code = 128 + signum
        super().__init__(f"{self.name} {detail}".strip())


class SignalStop:
    """While entered, SIGINT and SIGTERM stop the program cleanly instead of killing it (SIGTERM) or raising
    KeyboardInterrupt wherever it lands (SIGINT). Until `defer()` is called a signal raises Interrupted at once
    (nothing is in flight yet); after it, the signal is only recorded in `signum` (first one wins) so that the
    caller can finish the work in hand, save, and stop where it checks. Later signals are then ignored, so a
    second Ctrl-C cannot break the final save (SIGKILL still ends the process; the checkpoints are atomic).
    Outside the main thread (where Python cannot take signals) it does nothing; ignored signals stay ignored."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)
    RETRY_S = 0.2

    def __init__(self):
        self.signum: int | None = None
        self._deferred = False
        self._old: dict = {}
        self._old_unraisable = None

    def _handle(self, signum, frame):
        if self.signum is None:
            self.signum = signum
            if not self._deferred:
                self._deferred = True  # the stop is under way: ignore further signals while it unwinds
                self._retry(True)
                raise Interrupted(signum)

    def _retry(self, on: bool) -> None:
        """A signal's exception can land in a garbage-collection callback or a __del__, where Python prints and drops
        it and the program runs on; so until the caller has caught it, raise it again every RETRY_S (SIGALRM)."""
        if not hasattr(signal, "setitimer") or threading.current_thread() is not threading.main_thread():
            return
        if on:
            self._old.setdefault(signal.SIGALRM, signal.signal(signal.SIGALRM, self._again))
            signal.setitimer(signal.ITIMER_REAL, self.RETRY_S, self.RETRY_S)
        elif signal.SIGALRM in self._old:
            signal.setitimer(signal.ITIMER_REAL, 0.0)

    def _again(self, signum, frame):
        raise Interrupted(self.signum)

    def _unraisable(self, unraisable) -> None:
        """Where Python drops a stop (a garbage-collection callback, a __del__) it would print it as "Exception
        ignored" with a traceback; the retry raises it again anyway, so say nothing. Anything else is printed as
        before."""
        if not isinstance(unraisable.exc_value, Interrupted):
            self._old_unraisable(unraisable)

    def caught(self) -> None:
        """The caller has the Interrupted in hand: stop raising it again."""
        self._retry(False)

    def defer(self) -> None:
        self._deferred = True
        if self.signum is not None:  # arrived just before: stop now, nothing was started
            raise Interrupted(self.signum)

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def __enter__(self) -> "SignalStop":
        if threading.current_thread() is threading.main_thread():
            # a signal the parent set to be ignored (a background job's SIGINT) stays ignored, as Python does
            self._old = {s: signal.signal(s, self._handle) for s in self.SIGNALS
                         if signal.getsignal(s) is not signal.SIG_IGN}
            self._old_unraisable, sys.unraisablehook = sys.unraisablehook, self._unraisable
        return self

    def __exit__(self, *exc) -> None:
        self._retry(False)
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old = {}
        if self._old_unraisable is not None:
            sys.unraisablehook, self._old_unraisable = self._old_unraisable, None


def run_main(prog: str, main, argv=None):
    """Run a CLI's `main` that keeps nothing worth saving in flight (it writes its outputs when it finishes): SIGINT
    (Ctrl-C) or SIGTERM stops it with one line on stderr and exit status 128 + the signal, instead of a traceback
    from wherever the signal landed."""
    with SignalStop() as stop:
        try:
            return main(argv)
        except Interrupted as e:
            stop.caught()
            print(f"[{prog}] stopped by {e.name}; outputs are written when a run finishes, so this one's are missing "
                  "or incomplete", file=sys.stderr, flush=True)
            raise SystemExit(e.exit_code) from None
