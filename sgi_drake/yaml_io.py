"""Strict YAML reading, shared by scenarios, hand descriptions and manifests (the bottom
layer: imports nothing of sgi_drake)."""

from __future__ import annotations

import functools
from pathlib import Path

MAX_YAML_BYTES = 1_000_000


class YamlError(ValueError):
    """A YAML file that cannot be read: missing, too large, not UTF-8, malformed, or with
    aliases; the message starts with the path."""


@functools.cache
def _loader():
    import yaml

    class NoAliasLoader(yaml.SafeLoader):
        """SafeLoader without aliases: ``*name`` can expand a few bytes into gigabytes."""

        def compose_node(self, parent, index):
            if self.check_event(yaml.AliasEvent):
                mark = self.peek_event().start_mark
                raise YamlError(f"line {mark.line + 1}: YAML aliases (*name) are not allowed "
                                "in a scenario")
            return super().compose_node(parent, index)

    return NoAliasLoader


def read_yaml(path: Path):
    """The data of the YAML file ``path`` (at most MAX_YAML_BYTES, UTF-8, no aliases), or
    YamlError naming the file and what is wrong."""
    import yaml

    path = Path(path)
    try:
        if path.is_dir():
            raise YamlError(f"{path}: is a directory, not a YAML file")
        with open(path, "rb") as stream:
            raw = stream.read(MAX_YAML_BYTES + 1)
    except OSError as err:
        raise YamlError(f"{path}: cannot read: {err.strerror}") from None
    if len(raw) > MAX_YAML_BYTES:
        raise YamlError(f"{path}: larger than {MAX_YAML_BYTES // 1000} kB: not a scenario file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise YamlError(f"{path}: not UTF-8 text (byte 0x{raw[err.start]:02x} at offset "
                        f"{err.start})") from None
    try:
        return yaml.load(text, Loader=_loader())  # noqa: S506 (a SafeLoader)
    except YamlError as err:
        raise YamlError(f"{path}: {err}") from None
    except yaml.YAMLError as err:
        message = " ".join(str(err).split())
        raise YamlError(f"{path}: malformed YAML: {message[:200]}") from None
    except RecursionError:
        raise YamlError(f"{path}: malformed YAML: nested too deeply") from None
