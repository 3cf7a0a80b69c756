"""The crates this workspace builds only to run while compiling (proc macros, build
scripts, and the crates only they use), one name a line: the packages that Cargo.toml
builds at opt-level 0 (see the comment there). Run from the workspace root:

    python3 docs/bench/host_crates.py

It reads `cargo metadata` for the host platform and walks the dependency graph from
the workspace members: a dependency reached through a build dependency or a proc macro
runs on the host; one also reached as a normal dependency is left out (it runs in our
code too, and opt-level 2 is what it needs there)."""
import json
import subprocess


def host_only(meta):
    packages = {p["id"]: p for p in meta["packages"]}
    nodes = {n["id"]: n for n in meta["resolve"]["nodes"]}
    members = set(meta["workspace_members"])

    def is_proc_macro(pid):
        return any("proc-macro" in t["kind"] for t in packages[pid]["targets"])

    seen, target, host = set(), set(), set()
    stack = [(m, False) for m in members]
    while stack:
        pid, on_host = stack.pop()
        if (pid, on_host) in seen:
            continue
        seen.add((pid, on_host))
        (host if on_host else target).add(pid)
        for dep in nodes[pid]["deps"]:
            for kind in dep["dep_kinds"]:
                h = on_host or kind["kind"] == "build" or is_proc_macro(dep["pkg"])
                stack.append((dep["pkg"], h))
    target_names = {packages[p]["name"] for p in target}
    return sorted(
        {packages[p]["name"] for p in host if p not in members} - target_names
    )


def main():
    triple = next(
        line.split()[1]
        for line in subprocess.run(
            ["rustc", "-vV"], capture_output=True, text=True, check=True
        ).stdout.splitlines()
        if line.startswith("host:")
    )
    meta = json.loads(
        subprocess.run(
            ["cargo", "metadata", "--format-version", "1", "--filter-platform", triple],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    )
    for name in host_only(meta):
        print(name)


if __name__ == "__main__":
    main()
