"""The repository stands alone: no tracked file points outside it, every "SPEC §n" it cites is a
section of the in-repo digest, and the lock pins what pyproject declares."""

from __future__ import annotations

import re
import subprocess
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tracked_text_files() -> list[Path]:
    try:
        cmd = ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"]
        out = subprocess.run(cmd, cwd=ROOT, capture_output=True, check=True).stdout.decode()
        files = [ROOT / p for p in out.split("\0") if p]
    except (OSError, subprocess.CalledProcessError):  # not a git checkout (an sdist)
        skip = {".git", ".venv", "runs", "__pycache__"}
        files = [p for p in ROOT.rglob("*") if p.is_file() and not skip & set(p.parts)]
    texts = []
    for p in files:
        if p.suffix in {".png", ".jpg", ".mp4", ".npz", ".rrd", ".parquet"} or not p.is_file():
            continue
        texts.append(p)
    return texts


# Written in pieces so that this file does not match its own patterns.
_OUTSIDE = [
    re.compile(r"\.\./" + "shared"),
    re.compile("/" + r"work/(main|shared)"),
    re.compile(r"(?<![\w.])/" + r"(root|home)/\w"),
    re.compile("seeds/" + r"\d{3}_"),
]


def test_no_tracked_file_names_a_path_outside_the_repository():
    hits = []
    for p in _tracked_text_files():
        try:
            text = p.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for n, line in enumerate(text.splitlines(), 1):
            if any(r.search(line) for r in _OUTSIDE):
                hits.append(f"{p.relative_to(ROOT)}:{n}: {line.strip()[:100]}")
    assert not hits, "paths outside the repository:\n" + "\n".join(hits)


def test_every_cited_spec_section_exists_in_the_digest():
    spec = (ROOT / "docs" / "SPEC.md").read_text(encoding="utf-8")
    sections = set(re.findall(r"^#{2,3} (\d+(?:\.\d+)?)\.? ", spec, flags=re.M))
    assert {"1", "2.1", "2.2", "2.3", "3.1", "4.1", "4.2", "4.3", "5", "6"} <= sections
    cited: dict[str, str] = {}
    for p in _tracked_text_files():
        try:
            text = p.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for m in re.finditer(r"SPEC\]?(?:\(SPEC\.md\))? §(\d+(?:\.\d+)?)", text):
            cited.setdefault(m.group(1), str(p.relative_to(ROOT)))
    assert cited, "no SPEC citation found: the pattern is stale"
    missing = {s: f for s, f in cited.items() if s not in sections}
    assert not missing, f"cited SPEC sections that docs/SPEC.md lacks: {missing}"


def _name(req: str) -> str:
    return re.split(r"[<>=!~; \[]", req, maxsplit=1)[0].lower().replace("_", "-")


def _lock() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if "==" in line:
            name, rest = line.split("==", 1)
            pins.setdefault(name.strip().lower(), rest.split(";")[0].strip())
    return pins


def test_every_dependency_has_a_tested_range_and_a_locked_version_inside_it():
    from packaging.requirements import Requirement

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = list(meta["dependencies"])
    for extra in ("test", "ray"):
        reqs += meta["optional-dependencies"][extra]
    pins = _lock()
    for text in reqs:
        req = Requirement(text)
        ops = {s.operator for s in req.specifier}
        assert ">=" in ops and "<" in ops, f"{text}: needs a lower and an upper bound"
        name = _name(text)
        assert name in pins, f"{name} is not in requirements.lock"
        assert req.specifier.contains(pins[name]), (
            f"requirements.lock pins {name}=={pins[name]}, outside {text}")


@pytest.mark.parametrize("name", ["mujoco", "rerun-sdk", "numba"])
def test_the_locked_core_packages_are_what_is_installed_in_a_locked_venv(name):
    """Meaningful only in the locked pass of CI: a venv built from the lock must hold exactly the
    locked core packages; other venvs (newest/lowest passes, a developer's) skip."""
    import importlib.metadata as md
    import os

    if os.environ.get("UAV_MJ_LOCKED_VENV") != "1":
        pytest.skip("not the locked CI pass (UAV_MJ_LOCKED_VENV=1)")
    assert md.version(name) == _lock()[name]
