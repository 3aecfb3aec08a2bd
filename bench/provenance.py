"""Provenance of the peer-comparison results files (bench/python_vs_*.py): commit, date, host."""
import os
import platform
import subprocess
import time


def commit():
    """$GROVE_COMMIT (the device copy has no .git), else git's HEAD, else "unknown"."""
    if os.environ.get("GROVE_COMMIT"):
        return os.environ["GROVE_COMMIT"]
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=os.path.dirname(os.path.abspath(__file__))).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def cpu_name():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def header(tool, device, protocol):
    """The common top of a results file."""
    return dict(tool=tool, commit=commit(), date=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                host=dict(name=platform.node(), cpu=cpu_name(), cores=os.cpu_count()), device=device,
                driver=os.environ.get("GROVE_DRIVER"), protocol=protocol)
