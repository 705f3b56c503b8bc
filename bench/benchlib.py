"""What the comparison scripts in bench/ share: their virtualenv, and the
contract's sequence-folder ground truth and IoU."""

import math
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV = ROOT / "bench" / ".venv"


def ensure_venv(packages, modules):
    """Re-executes the calling script inside bench/.venv, creating the venv and
    installing `packages` by name when one of `modules` does not import there."""
    python = VENV / "bin" / "python"
    if Path(sys.prefix).resolve() == VENV.resolve():
        return
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
    probe = "import " + ", ".join(modules)
    if subprocess.run([str(python), "-c", probe], capture_output=True).returncode != 0:
        subprocess.run([str(python), "-m", "pip", "install", "-q", *packages], check=True)
    script = os.path.abspath(sys.argv[0])
    os.execv(str(python), [str(python), script, *sys.argv[1:]])


def read_groundtruth(seq):
    """One box (x, y, w, h) or None per line of groundtruth.txt (or OTB's
    groundtruth_rect.txt); NaN or all-zero lines are None."""
    path = next((seq / n for n in ("groundtruth.txt", "groundtruth_rect.txt") if (seq / n).is_file()), None)
    if path is None:
        sys.exit(f"{seq}: no groundtruth.txt or groundtruth_rect.txt")
    boxes = []
    for line in path.read_text().rstrip().splitlines():
        values = [float(v) for v in line.replace(",", " ").replace("\t", " ").split()]
        absent = any(math.isnan(v) for v in values) or all(v == 0 for v in values)
        boxes.append(None if absent else tuple(values))
    return boxes


def iou(a, b):
    """IoU in continuous coordinates (no +1), as the contract."""
    ix = max(0.0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = a[2] * a[3] + b[2] * b[3] - inter
    return inter / union if union > 0 else 0.0
