"""Message definitions and type hashes as rosbag2 stores them, from the installed interfaces."""

from __future__ import annotations

import json
import re
import sys
from functools import cache
from pathlib import Path

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
              "int32", "uint32", "int64", "uint64", "string", "wstring"}
SEPARATOR = "=" * 80


def msg_class(type_name: str):
    """The Python class of an installed message type ``pkg/msg/Name``."""
    import importlib

    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _share(pkg: str) -> Path:
    """Share directory of an interface package: the ament index, else this interpreter's prefix
    (where the ROS wheels install theirs)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        return Path(get_package_share_directory(pkg))
    except PackageNotFoundError:
        path = Path(sys.prefix) / "share" / pkg
        if path.is_dir():
            return path
        raise


def _split(type_name: str) -> tuple[str, str]:
    pkg, _kind, name = type_name.split("/")
    return pkg, name


@cache
def msg_text(type_name: str) -> str:
    """The ``.msg`` text of ``pkg/msg/Type``."""
    pkg, name = _split(type_name)
    return (_share(pkg) / "msg" / f"{name}.msg").read_text()


def _field_types(text: str, own_pkg: str) -> list[str]:
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        ftype = line.split()[0]  # constants have primitive types: skipped below
        base = re.sub(r"\[.*\]$", "", ftype)
        base = re.sub(r"<=\d+$", "", base)
        if base in PRIMITIVES:
            continue
        if base == "Header":
            out.append("std_msgs/msg/Header")
        elif "/" in base:
            pkg, name = base.split("/")[0], base.split("/")[-1]
            out.append(f"{pkg}/msg/{name}")
        else:
            out.append(f"{own_pkg}/msg/{base}")
    return out


@cache
def message_definition(type_name: str) -> str:
    """Full definition in rosbag2's ``ros2msg`` layout: the type's text, then each dependency
    once, depth first, after a line of 80 '=' and ``MSG: pkg/Type``."""
    seen: list[str] = []

    def visit(t: str) -> None:
        for dep in _field_types(msg_text(t), t.split("/")[0]):
            if dep not in seen and dep != type_name:
                seen.append(dep)
                visit(dep)

    visit(type_name)
    parts = [msg_text(type_name).rstrip("\n")]
    for dep in seen:
        pkg, name = _split(dep)
        parts.append(f"{SEPARATOR}\nMSG: {pkg}/{name}\n{msg_text(dep).rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


@cache
def type_hash(type_name: str) -> str:
    """REP-2011 ``RIHS01_...`` hash that rosidl generated for the type."""
    pkg, name = _split(type_name)
    data = json.loads((_share(pkg) / "msg" / f"{name}.json").read_text())
    for entry in data["type_hashes"]:
        if entry["type_name"] == type_name:
            return entry["hash_string"]
    raise KeyError(f"no type hash for {type_name}")
