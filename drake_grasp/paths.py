"""Where the project's files live (kept free of heavy imports: the CLI reads it at start-up)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODELS_DIR = ROOT / "models"
DEFAULT_GRCONVNET = MODELS_DIR / "grconvnet_c16_rgbd.pt"
DEFAULT_COSTTOGO = MODELS_DIR / "costtogo.pt"
