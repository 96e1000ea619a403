"""What the pushing and the Panda policies share on disk: `config.json` + `model.safetensors`.

`ConfigFile` is mixed into a policy config dataclass (to_dict / save / load; the class supplies
`from_dict`, where its own compatibility rules live); `SafetensorsCheckpoint` into the model
(save_pretrained / from_pretrained / num_parameters; the class names its `config_class`). No
pickle anywhere: weights are safetensors, the config is JSON.
"""
from __future__ import annotations

import json
from dataclasses import asdict, fields
from pathlib import Path

CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"


class ConfigFile:
    """to_dict (tuples as lists), save(directory) and load(directory) for a config dataclass."""

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def check_fields(cls, d: dict) -> None:
        """ValueError naming the keys of `d` the config does not have."""
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown {cls.__name__} fields {sorted(unknown)}")

    def save(self, directory: str | Path) -> None:
        (Path(directory) / CONFIG_NAME).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, directory: str | Path):
        path = Path(directory) / CONFIG_NAME
        if not path.exists():
            raise FileNotFoundError(f"no {CONFIG_NAME} in {directory}")
        return cls.from_dict(json.loads(path.read_text()))


class SafetensorsCheckpoint:
    """save_pretrained / from_pretrained / num_parameters for an nn.Module with a ConfigFile config."""

    config_class: type = None
    weights_metadata: dict = {"format": "pt"}

    def save_pretrained(self, directory: str | Path) -> None:
        from safetensors.torch import save_file

        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        self.config.save(directory)
        state = {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}
        save_file(state, str(directory / WEIGHTS_NAME), metadata=dict(self.weights_metadata))

    @classmethod
    def from_pretrained(cls, directory: str | Path, device: str = "cpu"):
        from safetensors.torch import load_file

        directory = Path(directory)
        weights = directory / WEIGHTS_NAME
        if not weights.exists():
            raise FileNotFoundError(f"no {WEIGHTS_NAME} in {directory}")
        model = cls(cls.config_class.load(directory))
        model.load_state_dict(load_file(str(weights)), strict=True)
        return model.to(device).eval()

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())
