"""Slim the image's venv (run inside the Dockerfile's deps stage).

Wheels cannot carry symlinks, so shared libraries arrive as full copies under
each soname (casadi: libfoo.so, libfoo.so.1, libfoo.so.1.2.3). Replace such
byte-identical copies in one directory by relative symlinks to the longest
name, and drop casadi's C headers and static libraries: they serve only code
generation with a C compiler, and the image has none.
"""

import collections
import hashlib
import os
import shutil
import sys

root = sys.argv[1] if len(sys.argv) > 1 else "/opt/rrmpc"
saved = 0

for casadi in (os.path.join(dirpath, "casadi") for dirpath, dirs, _ in os.walk(root) if "casadi" in dirs):
    include = os.path.join(casadi, "include")
    if os.path.isdir(include):
        for dp, _, fs in os.walk(include):
            saved += sum(os.path.getsize(os.path.join(dp, f)) for f in fs)
        shutil.rmtree(include)
    for name in os.listdir(casadi):
        path = os.path.join(casadi, name)
        if name.endswith(".a") and os.path.isfile(path):
            saved += os.path.getsize(path)
            os.remove(path)

for dirpath, _, files in os.walk(root):
    groups = collections.defaultdict(list)
    for name in files:
        path = os.path.join(dirpath, name)
        if ".so" not in name or os.path.islink(path) or os.path.getsize(path) < 1 << 16:
            continue
        with open(path, "rb") as f:
            groups[hashlib.sha256(f.read()).hexdigest()].append(name)
    for names in groups.values():
        if len(names) < 2:
            continue
        keep = max(names, key=lambda n: (len(n), n))
        for name in names:
            if name != keep:
                path = os.path.join(dirpath, name)
                saved += os.path.getsize(path)
                os.remove(path)
                os.symlink(keep, path)

print(f"slim-venv: {saved / 1e6:.0f} MB saved")
