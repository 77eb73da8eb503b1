# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The campaign manifest (ICD section 8): which flights to reduce, with which parameters.

A manifest is a JSON or YAML mapping with a list ``flights``; each entry has at least
``id``, ``bag`` and ``params`` and optionally ``truth``, paths relative to the
manifest's folder. Other keys of an entry (the Monte Carlo draw, notes) are kept and
ignored. Paths are resolved here but never checked: on a cluster they are read by the
workers, and a flight whose bag is missing fails alone, with its reason.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Optional

#: what a flight id may be: a folder name under ``DIR/flights/``
_ID = re.compile(r'^[A-Za-z0-9_][A-Za-z0-9_.+-]{0,127}$')


class ManifestError(ValueError):
    """A manifest was refused; the message is one line naming the file and the problem."""


@dataclass(frozen=True)
class Flight:
    """
    One flight of a campaign.

    Attributes
    ----------
    id : str
        Its folder name under ``DIR/flights/``.
    bag : str
        The bag to reduce (absolute, or as given when the manifest's folder is unknown).
    params : str
        Its ROS 2 parameter file.
    truth : str or None
        A truth file (``state: value`` JSON, as ``bags/*.truth.json``).
    extra : dict
        The entry's other keys (a Monte Carlo draw, for instance).
    """

    id: str
    bag: str
    params: str
    truth: Optional[str] = None
    extra: dict[str, Any] = field(default_factory=dict, compare=False)

    def entry(self, base: Optional[Path] = None) -> dict[str, Any]:
        """
        Return the flight as a manifest entry.

        Parameters
        ----------
        base : Path, optional
            Write paths relative to this folder where they lie under it.

        Returns
        -------
        dict
        """
        def rel(path: str) -> str:
            if base is None:
                return path
            try:
                return str(Path(path).relative_to(base))
            except ValueError:
                return path
        out: dict[str, Any] = {'id': self.id, 'bag': rel(self.bag), 'params': rel(self.params)}
        if self.truth is not None:
            out['truth'] = rel(self.truth)
        out.update(self.extra)
        return out


def _read_document(path: Path) -> Any:
    """Parse JSON or YAML (JSON first when the name says so)."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise ManifestError(f'{path}: cannot read the manifest ({exc.strerror or exc})'
                            ) from None
    try:
        if path.suffix.lower() == '.json':
            return json.loads(text)
        import yaml

        return yaml.safe_load(text)
    except ValueError as exc:
        raise ManifestError(f'{path}: not valid JSON ({exc})') from None
    except Exception as exc:   # yaml.YAMLError and its kin: one line is enough
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ManifestError(f'{path}: not valid YAML ({first})') from None


def _path(value: Any, key: str, where: str, base: Path) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ManifestError(f'{where}: {key!r} must be a non-empty path string')
    p = Path(value).expanduser()
    return str(p if p.is_absolute() else (base / p))


def _flight(entry: Any, index: int, path: Path, base: Path) -> Flight:
    where = f'{path}: flights[{index}]'
    if not isinstance(entry, dict):
        raise ManifestError(f'{where}: expected a mapping with id, bag and params')
    for key in ('id', 'bag', 'params'):
        if key not in entry:
            raise ManifestError(f'{where}: missing {key!r}')
    fid = entry['id']
    if isinstance(fid, int) and not isinstance(fid, bool):
        fid = str(fid)
    if not isinstance(fid, str) or not _ID.match(fid):
        raise ManifestError(f'{where}: id {fid!r} is not a folder name (letters, digits, '
                            "'_', '.', '+', '-'; not starting with '.' or '-')")
    truth = entry.get('truth')
    extra = {k: v for k, v in entry.items() if k not in ('id', 'bag', 'params', 'truth')}
    return Flight(id=fid, bag=_path(entry['bag'], 'bag', where, base),
                  params=_path(entry['params'], 'params', where, base),
                  truth=None if truth is None else _path(truth, 'truth', where, base),
                  extra=extra)


def load_manifest(path: str | Path) -> list[Flight]:
    """
    Read and check a campaign manifest.

    Parameters
    ----------
    path : str or Path
        JSON (``.json``) or YAML file.

    Returns
    -------
    list of Flight
        In the manifest's order, paths resolved against its folder.

    Raises
    ------
    ManifestError
        Unreadable, not a mapping with a non-empty ``flights`` list, an entry without
        ``id``, ``bag`` or ``params``, an id that is not a folder name, or a repeated id.
    """
    path = Path(path)
    doc = _read_document(path)
    if not isinstance(doc, dict) or 'flights' not in doc:
        raise ManifestError(f'{path}: expected a mapping with a list "flights"')
    entries = doc['flights']
    if not isinstance(entries, list) or not entries:
        raise ManifestError(f'{path}: "flights" must be a non-empty list')
    base = path.resolve().parent
    flights = [_flight(e, i, path, base) for i, e in enumerate(entries)]
    seen: set[str] = set()
    for f in flights:
        if f.id in seen:
            raise ManifestError(f'{path}: flight id {f.id!r} appears twice')
        seen.add(f.id)
    return flights


def write_manifest(path: str | Path, flights: Iterable[Flight],
                   header: Optional[dict[str, Any]] = None) -> Path:
    """
    Write a manifest atomically (JSON, one flight a line), paths relative to its folder.

    Parameters
    ----------
    path : str or Path
        The file (``.json``).
    flights : iterable of Flight
        Written as they come, so a long campaign's list is never held as text.
    header : dict, optional
        Top-level keys written before ``flights`` (what drew them, for instance).

    Returns
    -------
    Path
    """
    import os

    path = Path(path)
    base = path.resolve().parent
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    with open(tmp, 'w') as fh:
        fh.write('{\n')
        for key, value in (header or {}).items():
            fh.write(f'  {json.dumps(key)}: {json.dumps(value, sort_keys=True)},\n')
        fh.write('  "flights": [')
        for i, f in enumerate(flights):
            fh.write((',\n    ' if i else '\n    ') + json.dumps(f.entry(base)))
        fh.write('\n  ]\n}\n')
    os.replace(tmp, path)
    return path
