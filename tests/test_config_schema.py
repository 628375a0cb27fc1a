"""The config schema (workflow/schemas/config.schema.yaml) accepts the shipped config and rejects bad values,
validated as the workflow does (snakemake.utils.validate)."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml
from snakemake.exceptions import WorkflowError
from snakemake.utils import validate

REPO = Path(__file__).resolve().parents[1]
SCHEMA = str(REPO / "workflow" / "schemas" / "config.schema.yaml")
CONFIG = yaml.safe_load((REPO / "config.yaml").read_text())


def test_the_shipped_config_is_valid():
    validate(copy.deepcopy(CONFIG), schema=SCHEMA)


@pytest.mark.parametrize("section, key, value, words", [
    ("experiments", "trials", 0, "minimum"),
    ("experiments", "trials", "20", "integer"),
    ("experiments", "max_sim_time", 0.0, "exclusiveMinimum"),
    ("experiments", "selected", "e2_left", "array"),
])
def test_a_bad_value_is_rejected_naming_the_key(section, key, value, words):
    cfg = copy.deepcopy(CONFIG)
    cfg[section][key] = value
    with pytest.raises(WorkflowError) as err:
        validate(cfg, schema=SCHEMA)
    text = str(err.value)
    assert key in text and words in text, text
