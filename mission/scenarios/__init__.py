"""Built-in scenarios, shipped as editable TOML files beside this module."""

from __future__ import annotations

from importlib import resources


def names() -> tuple[str, ...]:
    return tuple(sorted(p.name.removesuffix(".toml") for p in resources.files(__name__).iterdir()
                        if p.name.endswith(".toml")))


def text(name: str) -> str:
    """The scenario's file text (raises KeyError for an unknown name)."""
    if name not in names():
        raise KeyError(name)
    return resources.files(__name__).joinpath(f"{name}.toml").read_text(encoding="utf-8")


def description(name: str) -> str:
    for line in text(name).splitlines():
        if line.startswith("description"):
            return line.split("=", 1)[1].strip().strip('"')
    return ""
