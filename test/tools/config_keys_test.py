#!/usr/bin/env python3
# Checks that the nodelet parameter files are true to the code: every key of
# config/{cooperative,perception,v2x_channel}.yaml (top level = a nodelet's private namespace)
# is read by a wrapper or core config reader under src/, found as a quoted name ("key",
# "parent/key" or a "prefix/" + "key" pair), and every key whose comment says "optional" is
# read with a default (optionalParam / param / a core config default) rather than required.
# A key left in a file after its reader is gone, or renamed on one side only, fails here.
# usage: config_keys_test.py PACKAGE_ROOT
import pathlib
import re
import sys

import yaml

FILES = ["cooperative.yaml", "perception.yaml", "v2x_channel.yaml"]


def leaf_keys(node, prefix=""):
    """(path relative to the namespace, value) of every leaf of a mapping."""
    for key, value in node.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            yield from leaf_keys(value, path + "/")
        else:
            yield path, value


def optional_paths(text):
    """Paths (namespace/.../key) of the keys whose line comment starts with 'optional'."""
    paths = set()
    stack = []  # (indent, key)
    for line in text.splitlines():
        m = re.match(r"(\s*)([A-Za-z0-9_]+):([^#]*)(#.*)?$", line)
        if not m:
            continue
        indent = len(m.group(1))
        while stack and stack[-1][0] >= indent:
            stack.pop()
        stack.append((indent, m.group(2)))
        if m.group(4) and re.match(r"#\s*optional", m.group(4)):
            paths.add("/".join(k for _, k in stack))
    return paths


def is_read(key, sources):
    """A quoted name of the key: "a/b/key", "key", ".../key" or a "head" + "_tail" pair."""
    last = key.split("/")[-1]
    if any(q in sources for q in (f'"{key}"', f'"{last}"', f'/{last}"')):
        return True
    parts = last.split("_")
    return any(
        f'"{"_".join(parts[:i])}"' in sources and f'"_{"_".join(parts[i:])}"' in sources for i in range(1, len(parts))
    )


def main():
    root = pathlib.Path(sys.argv[1])
    sources = "\n".join(p.read_text(errors="replace") for p in (root / "src").rglob("*.cpp"))
    sources += "\n".join(p.read_text(errors="replace") for p in (root / "include").rglob("*.h"))
    failures = []
    checked = 0
    for name in FILES:
        path = root / "config" / name
        text = path.read_text()
        data = yaml.safe_load(text)
        optional = optional_paths(text)
        for namespace, params in data.items():
            if not isinstance(params, dict):
                failures.append(f"{path}: top-level key {namespace} is not a nodelet namespace (mapping)")
                continue
            for key, _ in leaf_keys(params):
                checked += 1
                if not is_read(key, sources):
                    failures.append(f"{path}: {namespace}/{key} is not read anywhere under src/ or include/")
                    continue
                if f"{namespace}/{key}" in optional:
                    # Required keys go through requireParam; an optional one must not.
                    if re.search(r'requireParam<[^>]*>\([^,]*,\s*"' + re.escape(key) + r'"', sources):
                        failures.append(f"{path}: {namespace}/{key} is documented optional but read with requireParam")
    for f in failures:
        print("FAIL", f)
    print(f"config keys: {checked} checked, {len(failures)} failures")
    return 1 if failures or checked == 0 else 0


if __name__ == "__main__":
    sys.exit(main())
