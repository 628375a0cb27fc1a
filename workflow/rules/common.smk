# Config validation, paths and input functions shared by every rule.
import glob
import os

from snakemake.utils import validate

validate(config, schema="../schemas/config.schema.yaml")

INTERIM = config["paths"]["interim"]
REPORTS = config["paths"]["reports"]
LOGS = config["paths"]["logs"]
PKG = os.path.join(workflow.basedir, "src", "vicdmp")

_DEMO_PATTERNS = {"parquet": "*.parquet", "csv": "*.csv", "libfranka": "*.txt"}


def demo_files(wildcards):
    """The demonstration files of config demos.dir: a change to any reruns ingestion."""
    pattern = config["demos"]["pattern"] or _DEMO_PATTERNS[config["demos"]["format"]]
    return sorted(glob.glob(os.path.join(config["demos"]["dir"], pattern)))


def pkg(*modules):
    """Source files of the package modules a rule runs (Snakemake does not track imports)."""
    files = [os.path.join(PKG, m + ".py") for m in modules]
    return files + [os.path.join(PKG, "pipeline", "__init__.py"), os.path.join(PKG, "fileio.py")]


def all_targets():
    """Every final product of the default run."""
    return [
        f"{INTERIM}/skill.npz",
        f"{REPORTS}/figures/gmr_encoding.png",
        f"{REPORTS}/figures/stiffness.png",
    ]
