"""A benchmark's provenance block: rljax's (rljax.tools.machine.provenance) with the peers it ran.

A peer implementation (PureJaxRL, ...) is recorded by repository and commit, never by the local
folder it was loaded from, and that folder is kept out of the recorded command line too.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any, Mapping, Sequence

from rljax.tools import machine
from rljax.tools.machine import PROVENANCE_FIELDS, finish  # noqa: F401  (the block's other half)

PUBLIC_HOSTS = ("github.com", "gitlab.com", "bitbucket.org", "codeberg.org")
"""Hosts whose remote URLs name a repository anyone can fetch (others may be local mirrors)."""

PUREJAXRL_REPOSITORY = "github.com/luchris429/purejaxrl"
"""The peer the PPO and DQN benchmarks load from a local checkout (recorded by its commit)."""


def _repository_from_url(url: str) -> str | None:
    """"host/owner/name" from a public host's URL (https, ssh or scp-like), else None."""
    match = re.match(r"^(?:[a-z+]+://)?(?:[^@/]+@)?([A-Za-z0-9.-]+)[:/]+(.+?)/*$", url)
    if not match or match.group(1) not in PUBLIC_HOSTS:
        return None
    path = match.group(2)
    if path.endswith(".git"):
        path = path[: -len(".git")]
    return f"{match.group(1)}/{path}"


def _origin_url(folder: str | os.PathLike) -> str | None:
    """The URL of the git checkout's `origin` remote, or None (no such remote, git failed)."""
    try:
        done = subprocess.run(["git", "remote", "get-url", "origin"], cwd=folder, capture_output=True,
                              text=True, timeout=30, check=False)
    except subprocess.TimeoutExpired:
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def peer_source(path: str | os.PathLike, repository: str) -> dict[str, Any]:
    """A peer implementation by repository and commit: {"repository", "commit", "dirty", "reason"}.

    `path` is the local checkout (or a folder inside it, or a bare mirror) the peer was loaded
    from; it is read for its commit and never recorded. `repository` is what the caller knows it
    to be (e.g. "github.com/luchris429/purejaxrl"); where the checkout's origin is a public
    host's URL naming another repository (a fork), that one is recorded instead.
    """
    state = machine.git_state(path)
    if state["commit"] is not None:
        url = _origin_url(Path(path))
        remote = None if url is None else _repository_from_url(url)
        if remote is not None:
            repository = remote
    return {"repository": repository, **state}


def _without_paths(argv: Sequence[str], hidden: Mapping[str, str | os.PathLike]) -> list[str]:
    """argv with each word (or `--flag=value`'s value) that names a path of `hidden` (name ->
    path) replaced by "<name checkout>"; the program, argv[0], is left as it is."""
    replace = {}
    for name, path in hidden.items():
        for form in (str(path), os.path.abspath(path), os.path.realpath(path)):
            replace[form.rstrip("/") or form] = f"<{name} checkout>"

    def hide(word: str) -> str | None:
        for form in (word.rstrip("/") or word, os.path.realpath(word)):
            if form in replace:
                return replace[form]
        return None

    words = []
    for word in argv[1:]:
        flag, equals, value = word.partition("=")
        if hide(word) is not None:
            word = hide(word)
        elif equals and flag.startswith("-") and hide(value) is not None:
            word = f"{flag}={hide(value)}"
        words.append(word)
    return [*argv[:1], *words]


def provenance(
    peers: Mapping[str, tuple[str | os.PathLike, str]] | None = None,
    argv: Sequence[str] | None = None,
) -> dict[str, Any]:
    """The provenance block of a results file, taken before the measured work.

    peers: name -> (local path it was loaded from, repository such as
    "github.com/luchris429/purejaxrl"); each is recorded by repository and commit, and its path
    is replaced in the command line by "<name checkout>". argv: the command line (sys.argv).
    Call `finish(block)` after the work to record the load average after it. Keys:
    `PROVENANCE_FIELDS`.
    """
    peers = dict(peers or {})
    hidden = {name: path for name, (path, _) in peers.items()}
    block = machine.provenance(argv=_without_paths(sys.argv if argv is None else argv, hidden))
    block["peers"] = {name: peer_source(path, repository) for name, (path, repository) in peers.items()}
    return block
