"""The manifest of a model folder, ``manifest.json``: what the folder is, so that loading can tell that it still is.

A model folder (:mod:`agents.controllers.model_folder`) is read as a whole: the policy in ``model.zip`` acts as
the controller it was trained to be only with the ``config.yaml`` (its slew limit, its residual bound) and the
``normalization.npz`` it was trained with. The manifest, written by training's final save
(:func:`agents.workbench.runs.save_final`) and by ``atmotether ship``, records::

    {
     "format": 1,
     "algorithm": "ppo",
     "config_sha256": "...",           # SHA-256 of the canonical config (config_sha256)
     "observation_contract": {"version": 1, "sha256": "..."},
     "files": {"model.zip": "...", "config.yaml": "...", "normalization.npz": "...", "learning_curve.csv": "..."}
    }

and :func:`agents.controllers.model_folder.read_model_folder` refuses a folder whose files differ from it (a
``model.zip`` of another folder, a ``config.yaml`` edited, other statistics), whose algorithm or config is not
the one recorded, or whose observation contract (:func:`observation_contract`) is not this environment's,
naming the file. ``run.json`` is not hashed: it is the run's journal, which training rewrites after the final
save and on every resume; the one thing loading takes from it, the algorithm, is recorded in the manifest. A
run being resumed is refused as a model folder until its final save writes the manifest again (resuming
rewrites its config and learning curve first).

A folder without a manifest (one trained before manifests existed) is refused too. If you trust it, write one
("trust this folder as it is now")::

    python -m agents.controllers.manifest runs/ppo_s1

or :func:`agents.controllers.model_folder.write_manifest` from Python. The manifest guards against mistakes
(files mixed up between folders, edits), not against someone who can write the folder: they can rewrite the
manifest too. What keeps a hostile folder from running code is that nothing in it is unpickled
(:mod:`agents.controllers.sb3`).
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

from agents.errors import MissingFileError, RunFolderError, UserError, one_line
from agents.files import write_text
from tether_env.envs import observation as _observation

MANIFEST = "manifest.json"
#: The manifest's own format.
MANIFEST_FORMAT = 1
#: The version of AtmoTether-v0's observation contract (the entries, their order, scales and bounds of
#: :mod:`tether_env.envs.observation`); that module's ``OBSERVATION_CONTRACT_VERSION`` when it defines one.
OBSERVATION_CONTRACT_VERSION = int(getattr(_observation, "OBSERVATION_CONTRACT_VERSION", 1))
_CHUNK = 1 << 20


def file_sha256(path: Path) -> str:
    """The SHA-256 of the file at ``path``, hex."""
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        while block := fh.read(_CHUNK):
            digest.update(block)
    return digest.hexdigest()


def bytes_sha256(data: bytes) -> str:
    """The SHA-256 of ``data``, hex."""
    return hashlib.sha256(data).hexdigest()


def canonical_config(raw: Any) -> bytes:
    """A config mapping (as read from ``config.yaml``) as canonical JSON: keys sorted, no whitespace, ASCII."""
    try:
        return json.dumps(raw, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode()
    except (TypeError, ValueError) as err:
        raise RunFolderError(f"the config {raw!r} is not a plain mapping of JSON values ({err})") from None


def config_sha256(raw: Any) -> str:
    """The SHA-256 of :func:`canonical_config`: the same config gives the same hash however its YAML is written."""
    return bytes_sha256(canonical_config(raw))


def observation_contract() -> dict[str, Any]:
    """The observation contract of this AtmoTether-v0: :data:`OBSERVATION_CONTRACT_VERSION` and the SHA-256 of
    what :mod:`tether_env.envs.observation` defines (the entries' names and order, the state scales and bound,
    the observation and action spaces' bounds), so that a change there is seen even if nobody bumps the version."""
    obs_space, act_space = _observation.observation_space(), _observation.action_space()
    definition = {
        "n_obs": int(_observation.N_OBS),
        "names": list(_observation.OBSERVATION_NAMES),
        "scale": [float(x) for x in _observation.OBSERVATION_SCALE],
        "state_bound": float(_observation.STATE_BOUND),
        "observation_low": [float(x) for x in obs_space.low],
        "observation_high": [float(x) for x in obs_space.high],
        "action_low": [float(x) for x in act_space.low],
        "action_high": [float(x) for x in act_space.high],
    }
    text = json.dumps(definition, sort_keys=True, separators=(",", ":")).encode()
    return {"version": OBSERVATION_CONTRACT_VERSION, "sha256": bytes_sha256(text)}


def _rewrite_hint(folder: Path) -> str:
    return (
        f"if you trust {folder} as it is now, rewrite its manifest with `python -m agents.controllers.manifest "
        f"{folder}`"
    )


@dataclass(frozen=True)
class Manifest:
    """A model folder's ``manifest.json``.

    Attributes
    ----------
    algorithm
        One of :data:`agents.config.ALGORITHMS`.
    config_sha256
        :func:`config_sha256` of the folder's config.
    observation_contract
        :func:`observation_contract` when the folder was written.
    files
        The SHA-256 of each file, by name.
    """

    algorithm: str
    config_sha256: str
    observation_contract: Mapping[str, Any]
    files: Mapping[str, str]

    @classmethod
    def build(cls, folder: Path, algorithm: str, config_raw: Any, names: Sequence[str]) -> Manifest:
        """The manifest of ``folder`` as it is: the files ``names`` (each must exist) hashed."""
        files = {}
        for name in names:
            path = folder / name
            if not path.is_file():
                raise MissingFileError(f"{path} does not exist: a manifest vouches only for files that are there")
            files[name] = file_sha256(path)
        return cls(algorithm, config_sha256(config_raw), observation_contract(), MappingProxyType(files))

    def to_json(self) -> str:
        """The manifest as ``manifest.json`` holds it."""
        return json.dumps(
            {
                "format": MANIFEST_FORMAT,
                "algorithm": self.algorithm,
                "config_sha256": self.config_sha256,
                "observation_contract": dict(self.observation_contract),
                "files": dict(self.files),
            },
            indent=1,
        )

    def write(self, folder: Path) -> Path:
        """Replace ``folder/manifest.json`` (atomically); the path written."""
        path = folder / MANIFEST
        write_text(path, self.to_json() + "\n")
        return path

    @classmethod
    def read(cls, folder: Path) -> Manifest:
        """``folder/manifest.json``; a missing one is a :class:`MissingFileError` that says how to write one."""
        path = folder / MANIFEST
        if not path.is_file():
            raise MissingFileError(
                f"{folder}: {MANIFEST} is missing (it records what the folder is: the algorithm, the config, the "
                f"SHA-256 of each file; folders trained before manifests have none); {_rewrite_hint(folder)}"
            )
        try:
            data = json.loads(path.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise RunFolderError(f"{path} is not valid JSON ({one_line(err)}); {_rewrite_hint(folder)}") from None
        if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
            found = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise RunFolderError(
                f"{path}: format = {found!r} is not a manifest of format {MANIFEST_FORMAT}; {_rewrite_hint(folder)}"
            )
        contract, files = data.get("observation_contract"), data.get("files")
        well_formed = (
            isinstance(data.get("algorithm"), str)
            and isinstance(data.get("config_sha256"), str)
            and isinstance(contract, dict)
            and isinstance(files, dict)
            and all(isinstance(k, str) and isinstance(v, str) for k, v in files.items())
        )
        if not well_formed:
            raise RunFolderError(
                f"{path} lacks algorithm, config_sha256, observation_contract or files (a mapping of file names to "
                f"SHA-256 digests); {_rewrite_hint(folder)}"
            )
        return cls(data["algorithm"], data["config_sha256"], MappingProxyType(contract), MappingProxyType(files))

    def check(
        self, folder: Path, algorithm: str, config_raw: Any, required: Sequence[str], allowed: Sequence[str]
    ) -> None:
        """Refuse ``folder`` unless it is what this manifest says, naming the file that differs.

        Parameters
        ----------
        folder
            The model folder.
        algorithm
            The algorithm it is read as.
        config_raw
            Its config as read.
        required
            The files the manifest must vouch for (the policy, its config, its statistics).
        allowed
            The files a manifest may name (nothing outside the folder's own).
        """
        where = folder / MANIFEST
        unknown = sorted(set(self.files) - set(allowed))
        if unknown:
            raise RunFolderError(f"{where} names files {unknown}; a model folder's manifest names only {list(allowed)}")
        for name in required:
            if name not in self.files:
                raise RunFolderError(
                    f"{where} does not vouch for {name} (it lists {sorted(self.files)}); {_rewrite_hint(folder)}"
                )
        for name in [n for n in allowed if n in self.files]:
            path = folder / name
            if not path.is_file():
                raise MissingFileError(f"{path} is missing (its {MANIFEST} lists it)")
            actual = file_sha256(path)
            if actual != self.files[name]:
                raise RunFolderError(
                    f"{path} has SHA-256 {actual}, not the {self.files[name]} of its {MANIFEST}: it was changed or "
                    f"replaced after the folder was written (by training's final save or `atmotether ship`); put "
                    f"back the original, or {_rewrite_hint(folder)}"
                )
        if self.algorithm != algorithm:
            raise RunFolderError(
                f"{where}: algorithm = {self.algorithm!r}, but the folder is read as a {algorithm!r} model"
            )
        actual = config_sha256(config_raw)
        if actual != self.config_sha256:
            raise RunFolderError(
                f"{folder / 'config.yaml'}: the config's SHA-256 {actual} is not the {self.config_sha256} of its "
                f"{MANIFEST}; {_rewrite_hint(folder)}"
            )
        contract = observation_contract()
        if dict(self.observation_contract) != contract:
            raise RunFolderError(
                f"{where}: the policy was trained on observation contract {dict(self.observation_contract)}, but "
                f"this AtmoTether-v0 defines {contract} (tether_env/envs/observation.py): its observations mean "
                "something else now; retrain it"
            )


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m agents.controllers.manifest FOLDER [FOLDER ...] [--algorithm ALGO]``: trust each model folder as
    it is now and (re)write its manifest, after checking that it is complete and its config and statistics are
    valid; 0 when all were written, 2 (with one line on stderr) otherwise."""
    import argparse

    from agents.controllers.model_folder import write_manifest

    parser = argparse.ArgumentParser(
        prog="python -m agents.controllers.manifest",
        description="Trust model folders as they are now: (re)write their manifest.json.",
    )
    parser.add_argument("folders", type=Path, nargs="+", help="model folders (run folders of `atmotether train`)")
    parser.add_argument("--algorithm", help="the folders' algorithm (default: each one's run.json)")
    args = parser.parse_args(argv)
    try:
        for folder in args.folders:
            print(f"wrote {write_manifest(folder, args.algorithm)}")
    except UserError as err:
        print(f"{parser.prog}: error: {one_line(err)}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
