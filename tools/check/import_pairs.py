#!/usr/bin/env python3
"""Pairs of files of src/ that import each other: a `use` or a path through `crate::`,
`super::`, `self::` or a child module, resolved to the file that declares the module; test files
and inline test modules are not counted.

    tools/check/import_pairs.py [--siblings] [PREFIX...]      (from the repository root)

With PREFIXes, only pairs of files under them; with --siblings, only pairs of sibling modules
(a folder's files and subfolders among themselves, not a `mod.rs` and its own files). Prints one
line per pair; exits 1 when there is any (.ci/run, "layering")."""
import os, re, sys

args = sys.argv[1:]
siblings = "--siblings" in args
prefixes = [a for a in args if a != "--siblings"]
root = "src"
files = {}
for d, _, fs in os.walk(root):
    for f in fs:
        if f.endswith(".rs"):
            files[os.path.join(d, f)] = None

def module_of(path):
    rel = os.path.relpath(path, root)[:-3].split(os.sep)
    if rel[-1] in ("mod", "lib", "main"):
        rel = rel[:-1]
    return rel

mod_file = {tuple(module_of(p)): p for p in files if not p.endswith("main.rs")}

def resolve(parts):
    for n in range(len(parts), -1, -1):
        if tuple(parts[:n]) in mod_file:
            return mod_file[tuple(parts[:n])]
    return None

def code(text):
    out = []
    depth_test = None
    lines = text.split("\n")
    i = 0
    while i < len(lines):
        l = lines[i]
        if l.strip() == "#[cfg(test)]" and i + 1 < len(lines) and re.match(r"\s*mod \w+ \{", lines[i + 1]):
            # skip an inline test module to its closing brace at the same indentation
            ind = len(lines[i + 1]) - len(lines[i + 1].lstrip())
            i += 2
            while i < len(lines) and not (lines[i].startswith(" " * ind + "}") and len(lines[i]) - len(lines[i].lstrip()) == ind):
                i += 1
            i += 1
            continue
        out.append(re.sub(r'//.*|"(?:\\.|[^"\\])*"', "", l))
        i += 1
    return "\n".join(out)

edges = set()
for p in files:
    if p.endswith("tests.rs") or os.path.basename(p).startswith("fuzz_tests"):
        continue
    me = module_of(p)
    if p.endswith("main.rs"):
        continue
    here = me
    text = code(open(p).read())
    children = set(re.findall(r"^\s*(?:pub(?:\([^)]*\))? )?mod (\w+);", text, re.M))
    # expand `use a::{b, c::{d}}` into paths
    paths = []
    for m in re.finditer(r"\buse\s+([^;]+);", text):
        stack = [("", m.group(1).replace("\n", " "))]
        def expand(prefix, s):
            s = s.strip()
            b = s.find("{")
            if b < 0:
                return [prefix + s.split(" as ")[0].strip()]
            head = s[:b]
            inner = s[b + 1:s.rfind("}")]
            parts, depth, cur = [], 0, ""
            for ch in inner:
                if ch == "," and depth == 0:
                    parts.append(cur); cur = ""
                    continue
                depth += ch == "{"
                depth -= ch == "}"
                cur += ch
            parts.append(cur)
            out = []
            for q in parts:
                if q.strip():
                    out += expand(prefix + head, q)
            return out
        paths += expand("", m.group(1))
    paths += re.findall(r"(?<![\w:])((?:crate|super|self)(?:::\w+)+)", text)
    paths += [m.group(0) for c in children for m in re.finditer(r"(?<![\w:])" + c + r"(?:::\w+)+", text)]
    for path in paths:
        parts = [x for x in path.split("::") if x]
        if not parts:
            continue
        if parts[0] == "crate":
            base, rest = [], parts[1:]
        elif parts[0] in ("super", "self"):
            base = list(here)
            while parts and parts[0] in ("super", "self"):
                if parts[0] == "super":
                    base = base[:-1]
                parts = parts[1:]
            rest = parts
        elif parts[0] in children:
            base, rest = list(here), parts
        else:
            continue
        rest = [x for x in rest if x not in ("self", "*")]
        target = resolve(base + rest)
        if target and target != p:
            edges.add((p, target))

def keep(a, b):
    if prefixes and not all(any(x.startswith(p) for p in prefixes) for x in (a, b)):
        return False
    return not siblings or module_of(a)[:-1] == module_of(b)[:-1]

pairs = sorted({tuple(sorted(e)) for e in edges if (e[1], e[0]) in edges and keep(*e)})
for a, b in pairs:
    print(f"{a} <-> {b}")
sys.exit(1 if pairs else 0)
