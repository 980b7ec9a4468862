"""results/MANIFEST.json lists every result artefact in the tree, with its content hash, and
none of them is large."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
MANIFEST = RESULTS / "MANIFEST.json"
#: Files under results/ that describe the folder rather than being results.
NOT_LISTED = {"results/MANIFEST.json", "results/README.md"}
#: The largest file results/ may hold.
MAX_BYTES = 5 * 1024 * 1024


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _files_in_tree() -> set[str]:
    """Files under results/ as git tracks them in a checkout (tracked, and untracked but not
    ignored), else every file of the folder; paths relative to the repository root."""
    if (ROOT / ".git").exists() and shutil.which("git"):
        listed = subprocess.run(
            ["git", "ls-files", "--cached", "--others", "--exclude-standard", "--", "results"],
            cwd=ROOT, capture_output=True, text=True, check=False)
        if listed.returncode == 0:
            # a deletion not yet staged is still in the index: count only what exists
            return {p for p in listed.stdout.splitlines() if (ROOT / p).is_file()}
    return {p.relative_to(ROOT).as_posix() for p in RESULTS.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def entries() -> dict[str, dict]:
    content = json.loads(MANIFEST.read_text())
    out = {}
    for entry in content["files"]:
        assert entry["path"] not in out, f"{entry['path']} is listed twice in {MANIFEST.name}"
        out[entry["path"]] = entry
    return out


def test_every_file_under_results_is_in_the_manifest(entries):
    missing = sorted(_files_in_tree() - NOT_LISTED - entries.keys())
    assert not missing, f"files under results/ missing from results/MANIFEST.json: {missing}"


def test_every_entry_exists_with_its_hash_and_size(entries):
    problems = []
    for path, entry in sorted(entries.items()):
        file = ROOT / path
        if not file.is_file():
            problems.append(f"{path}: listed but not in the tree")
        elif _sha256(file) != entry["sha256"]:
            problems.append(f"{path}: sha256 {_sha256(file)}, the manifest has {entry['sha256']}")
        elif file.stat().st_size != entry["size"]:
            problems.append(f"{path}: {file.stat().st_size} bytes, "
                            f"the manifest has {entry['size']}")
    assert not problems, "\n".join(problems)


def test_every_entry_says_what_made_it(entries):
    keys = {"path", "task", "method", "data", "protocol", "settings", "budget", "seed",
            "command", "sha256", "size"}
    incomplete = {path: sorted(keys - entry.keys()) for path, entry in entries.items()
                  if not keys <= entry.keys()}
    assert not incomplete, f"manifest entries without {incomplete}"


def test_no_file_under_results_is_large():
    large = sorted(f"{p}: {(ROOT / p).stat().st_size / 2**20:.1f} MiB" for p in _files_in_tree()
                   if (ROOT / p).stat().st_size > MAX_BYTES)
    assert not large, f"files over {MAX_BYTES / 2**20:.0f} MiB under results/: {large}"
