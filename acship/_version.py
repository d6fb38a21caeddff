"""The package version (leaf: imported by outputs that record it)."""

__version__ = "0.1.0"

#: the packages whose versions a run folder and a study result record (distribution names)
RECORDED_PACKAGES = ("torch", "numpy", "gymnasium", "stable-baselines3", "filterpy", "scipy")

_ENVIRONMENT: dict | None = None


def _git_commit() -> str | None:
    """The commit of the git checkout acship is imported from (with '+dirty' when it has changes
    to tracked files), or None (an installed wheel, no git)."""
    import os
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if not os.path.exists(os.path.join(root, ".git")):
        return None
    try:
        head = subprocess.run(["git", "-C", root, "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5).stdout.strip()
        if not head:
            return None
        dirty = subprocess.run(["git", "-C", root, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return head + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def _cpu_model() -> str:
    import platform

    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment() -> dict:
    """What produced a result: python, acship (and its git commit when it runs from a checkout),
    the versions of :data:`RECORDED_PACKAGES` ('not installed' for a missing one), the CPU model and
    count (strings and numbers only: it goes into config.toml's [meta]).
    Computed once per process."""
    global _ENVIRONMENT
    if _ENVIRONMENT is None:
        import os
        import platform
        from importlib import metadata

        versions = {}
        for name in RECORDED_PACKAGES:
            try:
                versions[name] = metadata.version(name)
            except metadata.PackageNotFoundError:
                versions[name] = "not installed"   # TOML has no null
        _ENVIRONMENT = {"python": platform.python_version(), "acship": __version__,
                        "acship_commit": _git_commit() or "", "packages": versions, "cpu": _cpu_model(),
                        "cpus": os.cpu_count(), "platform": platform.platform()}
    return _ENVIRONMENT
