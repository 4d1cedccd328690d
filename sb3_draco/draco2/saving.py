"""Checks of a saved DRACO2 model before Stable-Baselines3 unpacks it, so that a wrong file gets one clear error."""

from __future__ import annotations

import io
import json
import pathlib
import zipfile
from typing import Any

__all__ = ["check_saved_model"]


def _resolve(path: str | pathlib.Path | io.BufferedIOBase) -> pathlib.Path | None:
    if not isinstance(path, (str, pathlib.Path)):
        return None  # a file object: Stable-Baselines3 reads it as it is
    candidate = pathlib.Path(path)
    return candidate if candidate.exists() else pathlib.Path(f"{path}.zip")


def check_saved_model(path: str | pathlib.Path | io.BufferedIOBase) -> None:
    """
    Raise one clear error when ``path`` is not a model saved by ``DRACO2.save``.

    :param path: the file given to ``DRACO2.load`` (``.zip`` may be left out, as with SB3)
    :raises FileNotFoundError: the file does not exist
    :raises ValueError: the file is not a zip archive, has no SB3 ``data`` entry, or was saved by another
        algorithm
    """
    file = _resolve(path)
    if file is None:
        return
    if not file.is_file():
        raise FileNotFoundError(f"DRACO2.load: {file} does not exist")
    try:
        with zipfile.ZipFile(file) as archive:
            data: Any = json.loads(archive.read("data").decode("utf-8"))
    except zipfile.BadZipFile as exc:
        raise ValueError(
            f"DRACO2.load: {file} is not a saved model (not a valid zip archive: {exc})"
        ) from None
    except KeyError:
        raise ValueError(
            f"DRACO2.load: {file} is not a saved Stable-Baselines3 model (no 'data' entry)"
        ) from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"DRACO2.load: {file} has a corrupt 'data' entry ({exc})") from None
    if not isinstance(data, dict) or "variant" not in data:
        policy = data.get("policy_class") if isinstance(data, dict) else None
        module = policy.get("__module__") if isinstance(policy, dict) else None
        saved_by = f" (its policy class comes from {module})" if module else ""
        raise ValueError(
            f"DRACO2.load: {file} was not saved by DRACO2{saved_by}; load it with its own algorithm"
        )
