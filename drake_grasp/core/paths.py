"""Where the project's files live (kept free of heavy imports: the CLI reads it at start-up)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MODELS_DIR = ROOT / "models"
RESULTS_DIR = ROOT / "results"
DEFAULT_GRCONVNET = MODELS_DIR / "grconvnet_c16_rgbd.pt"
DEFAULT_COSTTOGO = MODELS_DIR / "costtogo.pt"
# models/costtogo_m2.pt continued through two on-policy (DAgger) rounds with hard negatives
DEFAULT_COSTTOGO_M2H2 = MODELS_DIR / "costtogo_m2h2.pt"
# costtogo.pt's recipe on labels kept only where the grasp held (dataset visuomotor --holds)
DEFAULT_COSTTOGO_HOLDS = MODELS_DIR / "costtogo_holds.pt"
# the network methods' default: a pair, their predictions combined by the larger (the policy
# config's ensemble rule); CANONICAL_VISUOMOTOR_STORE holds its table (docs/artifacts.md). The two
# change together: the golden trials, the canonical-store test and the analysis tools read the store.
DEFAULT_VISUOMOTOR_NETWORKS = (DEFAULT_COSTTOGO_HOLDS, DEFAULT_COSTTOGO_M2H2)
CANONICAL_VISUOMOTOR_STORE = RESULTS_DIR / "visuomotor_holds"
# as the commands' help names it
DEFAULT_PAIR_TEXT = " and ".join(str(p.relative_to(ROOT)) for p in DEFAULT_VISUOMOTOR_NETWORKS)
