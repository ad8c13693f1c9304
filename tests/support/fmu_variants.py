"""FMU variants with one FMI interface taken out, for the ``--interface`` tests.

Not a test module (no ``test_`` prefix).  :func:`without_interface` copies an
FMU and deletes one interface element (``<ModelExchange>`` or
``<CoSimulation>``) from its ``modelDescription.xml``; the binaries stay, so the
copy runs on the interface it keeps.
"""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

_ELEMENT = {"ME": "ModelExchange", "CS": "CoSimulation"}


def offers(fmu: Path) -> set[str]:
    """The interfaces (``"ME"``, ``"CS"``) the FMU's model description declares."""
    with zipfile.ZipFile(fmu) as z:
        text = z.read("modelDescription.xml").decode("utf-8")
    return {k for k, tag in _ELEMENT.items() if re.search(rf"<{tag}\b", text)}


def without_interface(fmu: Path, kind: str, out: Path) -> Path:
    """A copy of ``fmu`` at ``out`` whose model description lacks the interface ``kind``."""
    tag = _ELEMENT[kind]
    pattern = re.compile(rf"<{tag}\b[^>]*/>|<{tag}\b.*?</{tag}>", re.S)
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = pattern.sub("", data.decode("utf-8")).encode("utf-8")
            dst.writestr(item, data)
    return out
