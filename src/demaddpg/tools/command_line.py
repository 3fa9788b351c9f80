"""The command line that reproduces a tool's output, as its files quote it ("Regenerate: ...")."""

from __future__ import annotations

import dataclasses


def command_line(program: str, options, default, positional: tuple[str, ...] = ()) -> str:
    """`program`, the values of the `positional` fields of the dataclass `options`, then a flag for every
    other field whose value differs from `default`'s, in field order: `--name` for True, `--no-name` for
    False, `--name a b` for a tuple, `--name value` otherwise (field `snake_case` as flag `--snake-case`)."""
    parts = [program] + [str(getattr(options, name)) for name in positional]
    for field in dataclasses.fields(options):
        value = getattr(options, field.name)
        if field.name in positional or value == getattr(default, field.name):
            continue
        flag = "--" + field.name.replace("_", "-")
        if value is True:
            parts.append(flag)
        elif value is False:
            parts.append(f"--no-{flag[2:]}")
        elif isinstance(value, (tuple, list)):
            parts.append(f"{flag} {' '.join(map(str, value))}")
        else:
            parts.append(f"{flag} {value}")
    return " ".join(parts)


__all__ = ["command_line"]
