"""Reproducible modelDescription.xml of the FMUs (FMI 2 and 3): no generation date,
rounded start values, a content-derived GUID / instantiation token, parameter
bounds.  No pythonfmu import here."""
from __future__ import annotations

import hashlib
import uuid
from xml.etree.ElementTree import tostring

import numpy as np

__all__ = ["reproducible_xml", "add_bounds", "round_start"]


def round_start(text):
    """Start values as the modelDescription writes them (8 significant digits)."""
    vals = [float(v) for v in text.split()]
    return " ".join("0" if abs(v) < 1e-9 else f"{v:.8g}" for v in vals)


def _bound_text(v, integer):
    return str(int(v)) if integer else repr(float(v))


def add_bounds(root, fmi_version: int, bounds: dict):
    """Write ``min``/``max`` attributes of the parameters with declared ranges."""
    if fmi_version == 2:
        for sv in root.iter("ScalarVariable"):
            b = bounds.get(sv.get("name"))
            if b is None:
                continue
            node = sv.find("Real")
            integer = node is None
            node = node if node is not None else sv.find("Integer")
            for attr, v in zip(("min", "max"), b):
                if np.isfinite(v):
                    node.set(attr, _bound_text(v, integer))
    else:
        for var in root.find("ModelVariables"):
            b = bounds.get(var.get("name"))
            if b is None:
                continue
            for attr, v in zip(("min", "max"), b):
                if np.isfinite(v):
                    var.set(attr, _bound_text(v, var.tag.startswith("Int")))
    return root


def reproducible_xml(root, fmi_version: int):
    """Make a modelDescription reproducible: no generation date, start values of inputs
    and outputs rounded to 8 significant digits (two constructions of a core object may
    differ by ~1e-10), GUID / instantiation token derived from the content."""
    root.attrib.pop("generationDateAndTime", None)
    if fmi_version == 2:
        for sv in root.iter("ScalarVariable"):
            if sv.get("causality") in ("input", "output"):
                real = sv.find("Real")
                if real is not None and real.get("start") is not None:
                    real.set("start", round_start(real.get("start")))
        attr, salt = "guid", "sbcontrol:"
    else:
        for var in root.find("ModelVariables"):
            if var.get("causality") in ("input", "output") and var.get("start") is not None:
                var.set("start", round_start(var.get("start")))
        attr, salt = "instantiationToken", "sbcontrol3:"
    root.set(attr, "")
    digest = hashlib.sha256(tostring(root)).hexdigest()
    root.set(attr, "{%s}" % uuid.uuid5(uuid.NAMESPACE_URL, salt + digest))
    return root
