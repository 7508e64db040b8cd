#!/usr/bin/env python3
"""Checks that `maturin build` (cargo on kdmp-py alone) resolves every dependency with the same
features as `cargo test --workspace`, so the wheel reuses the workspace's compiled faer, candle
and the rest instead of building second copies of them (about ten minutes on two cores).

Cargo unifies features over the packages being built: the workspace's other members (plotters'
`image` in xtask, proptest as a dev-dependency, ...) switch on features of shared crates that
kdmp-py's own tree does not, and a crate with other features is another build of it and of
everything above it. Host crates (proc-macros, build scripts and what they use) are unified apart
from the target's crates, so one crate may appear with two feature sets: the script compares the
sets of feature sets, not their union: each of kdmp-py's must be one of the workspace's. kdmp-py's Cargo.toml names the crates to align with the
workspace's features (the "feature alignment" blocks: `[dependencies]` for the target side,
`[build-dependencies]` for the host side); this script says which to add when the workspace
changes.

Exit code 0 when aligned, 1 with the list otherwise.
"""

import collections
import re
import subprocess
import sys


def features(*args: str) -> dict:
    out = subprocess.run(
        ["cargo", "tree", "-e", "features", "-f", "{p} {f}", "--prefix", "none", *args],
        check=True, capture_output=True, text=True,
    ).stdout
    found = collections.defaultdict(set)
    for line in out.splitlines():
        m = re.match(r"^(\S+) v(\S+)(?: \(([^)]*)\))?(?: (\S+))?", line.replace(" (*)", ""))
        if not m or " feature " in line:
            continue
        name, version, source, feats = m.groups()
        if feats is None and source is not None and "/" not in source:
            feats = source
        found[(name, version)].add(frozenset(set((feats or "").split(",")) - {""}))
    return found


def show(sets) -> str:
    return " | ".join(",".join(sorted(f)) or "(none)" for f in sorted(sets, key=sorted))


def main() -> int:
    py = features("-p", "kdmp-py")
    ws = features("--workspace")
    # A feature set of kdmp-py's alone that the workspace does not build is a second build; one
    # that only the workspace builds (a host copy kdmp-py's tree does not need) costs nothing.
    drift = [(k, ws.get(k, set()), py[k]) for k in sorted(py) if not py[k] <= ws.get(k, set())]
    if not drift:
        print("kdmp-py: dependency features match `cargo test --workspace` (no second build)")
        return 0
    print("kdmp-py would build these crates with other features than `cargo test --workspace`,")
    print("so the wheel would recompile them and everything that depends on them (faer, candle):")
    for (name, version), workspace, alone in drift:
        print(f"  {name} {version}: workspace builds it with [{show(workspace)}]; "
              f"kdmp-py alone with [{show(alone)}]")
    print("Add the missing features to a feature-alignment block of crates/kdmp-py/Cargo.toml")
    print("(`[build-dependencies]` when the odd set is a host crate's: under a proc-macro).")
    return 1


if __name__ == "__main__":
    sys.exit(main())
