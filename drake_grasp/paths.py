"""Where the project's files live (kept free of heavy imports: the CLI reads it at start-up)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODELS_DIR = ROOT / "models"
DEFAULT_GRCONVNET = MODELS_DIR / "grconvnet_c16_rgbd.pt"
DEFAULT_COSTTOGO = MODELS_DIR / "costtogo.pt"
DEFAULT_COSTTOGO_M2 = MODELS_DIR / "costtogo_m2.pt"  # trained on the labels of cost metric version 2
# the network methods' default: both, combined by control.visuomotor.ENSEMBLE (the larger prediction)
DEFAULT_VISUOMOTOR_NETWORKS = (DEFAULT_COSTTOGO, DEFAULT_COSTTOGO_M2)
