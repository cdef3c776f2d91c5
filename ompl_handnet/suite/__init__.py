"""Problem suites: procedural, seeded families of hand-planning problems with exact baselines
(:mod:`.families`, :mod:`.generate`); ``ompl-handnet suite generate FAMILY --n N --seed S --out DIR``."""
from .families import FAMILIES, Family, family_names
from .generate import check_candidate, exact_baseline, generate_suite, load_index, shipped_suites, suite_path

__all__ = ["FAMILIES", "Family", "family_names", "generate_suite", "check_candidate", "exact_baseline", "load_index",
           "suite_path", "shipped_suites"]
