"""Locate the Franka Panda URDF, SRDF and meshes of the installed example-robot-data package.

The package is installed by pip as a cmeel wheel: its files live under
``<site-packages>/cmeel.prefix/share/example-robot-data/robots/panda_description``.
``package://example-robot-data/...`` URIs of the URDF resolve against
:func:`package_share_dir`. The location is read from the installed
distribution's file list (``importlib.metadata``), never hard-coded.
"""

from __future__ import annotations

import functools
import importlib.metadata
from pathlib import Path

__all__ = ["package_share_dir", "panda_description_dir", "panda_urdf_path", "panda_srdf_path"]

_DISTRIBUTION = "example-robot-data"
_URDF_SUFFIX = "example-robot-data/robots/panda_description/urdf/panda.urdf"


@functools.cache
def package_share_dir() -> Path:
    """Folder that ``package://`` URIs of the Panda URDF resolve against.

    Returns
    -------
    Path
        The ``share`` folder that contains ``example-robot-data/``; so
        ``package://example-robot-data/robots/...`` is ``package_share_dir() / "example-robot-data/robots/..."``.

    Raises
    ------
    FileNotFoundError
        If the distribution is not installed or has no Panda URDF.
    """
    try:
        dist = importlib.metadata.distribution(_DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError as exc:
        raise FileNotFoundError(
            f"package_share_dir: distribution {_DISTRIBUTION!r} is not installed "
            "(pip install example-robot-data)"
        ) from exc
    for f in dist.files or ():
        if str(f).replace("\\", "/").endswith(_URDF_SUFFIX):
            urdf = Path(dist.locate_file(f)).resolve()
            if urdf.is_file():
                # .../share/example-robot-data/robots/panda_description/urdf/panda.urdf
                return urdf.parents[4]
    raise FileNotFoundError(
        f"package_share_dir: distribution {_DISTRIBUTION!r} has no file ending in {_URDF_SUFFIX!r}"
    )


def panda_description_dir() -> Path:
    """Folder ``.../example-robot-data/robots/panda_description`` (urdf/, srdf/, meshes/)."""
    return package_share_dir() / "example-robot-data" / "robots" / "panda_description"


def panda_urdf_path() -> Path:
    """Path of ``panda.urdf`` (7-DoF arm, Franka hand, ``panda_hand_tcp`` frame)."""
    return panda_description_dir() / "urdf" / "panda.urdf"


def panda_srdf_path() -> Path:
    """Path of ``panda.srdf`` (groups, default state, disabled collision pairs)."""
    return panda_description_dir() / "srdf" / "panda.srdf"
