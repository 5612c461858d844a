"""Name -> (settings dataclass, factory) registries, open to other packages.

Controllers and trajectory families are looked up here instead of in if-chains. A name
resolves, in order, to

1. a built-in entry (``pid``, ``sinusoid``, ...),
2. an entry point of the registry's group (``asvctl.controllers``, ``asvctl.trajectories``)
   declared by an installed package, e.g. in its ``pyproject.toml``::

       [project.entry-points."asvctl.controllers"]
       my-mpc = "my_package.control:MyMPC"

3. ``package.module:Class`` (or ``path/to/file.py:Class``) imported on the spot.

A *spec* is a name with optional settings, ``NAME[:key=value,key=value]``, e.g.
``sinusoid:amplitude=1.5,wavelength=6`` or ``pid:kp=[1,1,2]``; values are JSON
(numbers, ``true``/``false``, ``[lists]``) or else plain strings.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from .errors import InputError


@dataclass(frozen=True)
class Entry:
    """One registered name.

    ``settings`` is a dataclass whose fields are the options the name takes (None: the
    factory's keyword arguments, unchecked); ``factory(settings_instance)`` (or
    ``factory(**options)`` without a settings class) builds the object.
    """

    name: str
    factory: Callable[..., Any]
    settings: type | None = None
    help: str = ""


def parse_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """``"sinusoid:amplitude=1.5,wavelength=6"`` -> ``("sinusoid", {"amplitude": 1.5, "wavelength": 6})``.

    The name part may itself be ``module:Class``; settings follow the first ``:`` that is
    followed by ``key=`` (so a value may hold ``:`` or braces).
    """
    spec = str(spec).strip()
    name, params = spec, ""
    # settings start after the first ':' that is followed by key= (a value may itself hold ':' or '{')
    for m in re.finditer(":", spec):
        if re.match(r"\s*[A-Za-z_][A-Za-z0-9_]*\s*=", spec[m.end():]):
            name, params = spec[:m.start()], spec[m.end():]
            break
    else:  # no ':key=': settings after the last ':' with an '=' (to say which item is not key=value)
        if ":" in spec:
            head, tail = spec.rsplit(":", 1)
            if "=" in tail:
                name, params = head, tail
    if not name:
        raise InputError(f"'{spec}' names nothing; write NAME or NAME:key=value,...")
    options: dict[str, Any] = {}
    for item in split_top_level(params):
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", key):
            raise InputError(f"'{item}' in '{spec}' is not key=value (e.g. {name}:speed=0.3)")
        if key in options:
            raise InputError(f"'{key}' is given twice in '{spec}'")
        options[key] = parse_value(text.strip())
    return name, options


def split_top_level(text: str, keep_empty: bool = False) -> list[str]:
    """Split at commas outside brackets: ``"a=1,b=[1,2]"`` -> ``["a=1", "b=[1,2]"]``.

    Brackets are ``[]``, ``()`` and ``{}``. Blank parts are dropped unless ``keep_empty`` (the CLI's
    ``--set FIELD=V1,V2`` wants to see an empty value to refuse it).
    """
    parts, depth, cur = [], 0, ""
    for ch in text:
        depth += ch in "[({"
        depth -= ch in "])}"
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    if keep_empty:
        return parts + [cur]
    if cur.strip():
        parts.append(cur)
    return [p for p in parts if p.strip()]


def parse_value(text: str) -> Any:
    """A setting's value: JSON (bounded integers, limited depth), else the plain string."""
    from .fileio import loads_bounded

    try:
        return loads_bounded(text)
    except ValueError as exc:
        if "digits" in str(exc) or "nested" in str(exc):
            shown = text if len(text) <= 40 else text[:37] + "..."
            raise InputError(f"setting value {shown}: {exc}") from None
        return text


def build_settings(cls: type, options: dict[str, Any], what: str, base=None):
    """An instance of the dataclass ``cls`` from ``options`` (over ``base`` when given, else the defaults).

    Unknown keys and bad values are refused in one line; JSON lists become tuples and
    integers floats where the field's default is one.
    """
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = sorted(set(options) - set(names))
    if unknown:
        raise InputError(f"{what} has no setting '{unknown[0]}'; it takes {', '.join(names) or 'none'}")
    start = base if base is not None else cls()
    values = {}
    for key, value in options.items():
        default = getattr(start, key)
        if isinstance(default, tuple) and isinstance(value, list):
            value = tuple(value)
        elif isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        values[key] = value
    try:
        return dataclasses.replace(start, **values)
    except InputError as exc:
        raise InputError(f"{what}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what}: bad settings {options} ({exc})") from None


def import_object(target: str, what: str):
    """``package.module:Name`` or ``path/to/file.py:Name`` -> the object."""
    module_name, _, attr = target.partition(":")
    if not attr or not module_name:
        raise InputError(f"'{target}' is not module:Name")
    try:
        if module_name.endswith(".py"):
            path = Path(module_name)
            if not path.is_file():
                from .fileio import not_a_file

                raise InputError(f"{what} file {path} {not_a_file(path)}")
            key = f"asvctl_user_{re.sub(r'[^A-Za-z0-9_]', '_', str(path.resolve()))}"
            module = sys.modules.get(key)
            if module is None:
                spec = importlib.util.spec_from_file_location(key, path)
                module = importlib.util.module_from_spec(spec)
                sys.modules[key] = module
                spec.loader.exec_module(module)
        else:
            module = importlib.import_module(module_name)
    except InputError:
        raise
    except SystemExit as exc:
        raise InputError(f"{what} '{target}' called sys.exit({exc.code!r}) while being imported; a plug-in must not "
                         "end the program: fix it") from None
    except SyntaxError as exc:
        raise InputError(f"{what} file {module_name} does not compile (SyntaxError at line {exc.lineno}: {exc.msg}); "
                         "fix the file") from None
    except (ImportError, ValueError, TypeError) as exc:  # ValueError/TypeError: an empty or relative module name
        raise InputError(f"cannot import {module_name} for {what} '{target}' ({exc}); "
                         "install the package or add its folder to PYTHONPATH") from None
    try:
        return getattr(module, attr)
    except AttributeError:
        raise InputError(f"{module_name} has no '{attr}' (for {what} '{target}')") from None


def subclass_entry(base: type, what: str, shown: str) -> Callable[[str, Any], Entry]:
    """The ``entry_from_object`` of a registry whose plug-ins subclass ``base`` (``shown``: its public name);
    a ``Settings`` dataclass on the class, if any, holds its options."""
    def entry(name: str, obj: Any) -> Entry:
        if not (isinstance(obj, type) and issubclass(obj, base)):
            raise InputError(f"{what} '{name}' is {obj!r}, not a subclass of {shown}")
        settings = getattr(obj, "Settings", None)
        if settings is not None and dataclasses.is_dataclass(settings):
            return Entry(name, obj, settings)
        return Entry(name, obj)

    return entry


class Registry:
    """Names of one kind of object (``kind``: "controller", "trajectory") with entry-point group ``group``."""

    def __init__(self, kind: str, group: str, entry_from_object: Callable[[str, Any], Entry]):
        self.kind = kind
        self.group = group
        self._builtin: dict[str, Entry] = {}
        self._plugins: dict[str, Any] | None = None
        self._from_object = entry_from_object

    def register(self, name: str, factory: Callable[..., Any], settings: type | None = None, help: str = "") -> None:
        """Add (or replace) ``name``; a library user's own registration takes effect at once."""
        self._builtin[name] = Entry(name, factory, settings, help)

    def _entry_points(self) -> dict[str, Any]:
        if self._plugins is None:
            from importlib.metadata import entry_points

            self._plugins = {ep.name: ep for ep in entry_points(group=self.group)}
        return self._plugins

    def names(self) -> list[str]:
        """Built-in names, then those of installed plug-ins."""
        return list(self._builtin) + [n for n in self._entry_points() if n not in self._builtin]

    def entry(self, name: str) -> Entry:
        if name in self._builtin:
            return self._builtin[name]
        plugins = self._entry_points()
        if name in plugins:
            try:
                obj = plugins[name].load()
            except Exception as exc:  # a broken plug-in must not look like an asvctl crash
                raise InputError(f"{self.kind} '{name}' (entry point {plugins[name].value}) failed to load: "
                                 f"{type(exc).__name__}: {exc}") from None
            return self._from_object(name, obj)
        if ":" in name:
            return self._from_object(name, import_object(name, self.kind))
        raise InputError(f"unknown {self.kind} '{name}'; use one of {', '.join(self.names())} "
                         "or package.module:Class")

    def make(self, spec: str, **options):
        """Build the object ``spec`` names; ``options`` add to (and override) the spec's settings."""
        name, parsed = parse_spec(spec)
        entry = self.entry(name)
        parsed.update(options)
        if entry.settings is None:
            if parsed and name in self._builtin and _takes_no_settings(entry.factory):
                raise InputError(f"{self.kind} '{name}' takes no settings, got {', '.join(parsed)}; drop them (e.g. "
                                 f"--{self.kind} {name})")
            try:
                return entry.factory(**parsed)
            except InputError:
                raise
            except TypeError as exc:
                raise InputError(f"{self.kind} '{name}': bad settings {parsed} ({exc})") from None
            except Exception as exc:
                if name in self._builtin:
                    raise
                raise InputError(f"{self.kind} '{name}' failed to build: {type(exc).__name__}: {exc}".splitlines()[0]
                                 + "; fix the plug-in") from None
        base = parsed.pop("settings", None)
        if base is not None and not isinstance(base, entry.settings):
            raise InputError(f"{self.kind} '{name}': settings must be a {entry.settings.__name__}")
        own = {f.name for f in dataclasses.fields(entry.settings)}
        if "config" in parsed and "config" not in own:  # NAME:config=FILE|PRESET: settings from a file, then the spec's
            parsed = {**settings_file(parsed.pop("config"), name, self.kind), **parsed}
        settings = build_settings(entry.settings, parsed, f"{self.kind} '{name}'", base)
        if name in self._builtin:
            return entry.factory(settings)
        try:  # a plug-in's own constructor failing is the plug-in's error, said in one line
            return entry.factory(settings)
        except InputError:
            raise
        except (Exception, SystemExit) as exc:
            raise InputError(f"{self.kind} '{name}' failed to build: {type(exc).__name__}: {exc}".splitlines()[0]
                             + "; fix the plug-in") from None


#: where the shipped presets lie: ``NAME-PRESET.json`` (``nmpc-offset-free:config=tuned``)
PRESETS = Path(__file__).resolve().parent / "data" / "presets"
SETTINGS_SCHEMA = "asvctl.settings/1"


def _takes_no_settings(factory) -> bool:
    """Whether a settings-less factory (a class or function) takes no keyword arguments at all."""
    import inspect

    try:
        params = inspect.signature(factory).parameters.values()
    except (TypeError, ValueError):
        return False
    return not any(p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD, p.VAR_KEYWORD) for p in params)


def presets(name: str) -> list[str]:
    """The shipped presets of ``name``."""
    return sorted(p.stem[len(name) + 1:] for p in PRESETS.glob(f"{name}-*.json"))


def settings_file(ref, name: str, kind: str = "controller") -> dict[str, Any]:
    """The settings a ``config=`` value names: a JSON file of settings (flat, or ``asvctl.settings/1`` as
    ``asvctl tune`` writes it), or a shipped preset of ``name``."""
    from .fileio import read_json_file

    path = Path(str(ref))
    shipped = PRESETS / f"{name}-{ref}.json"
    if path.is_dir():
        raise InputError(f"{kind} '{name}': config={ref} is a folder; give a settings file (e.g. the best.json "
                         "`asvctl tune` writes) or a preset's name")
    if path.is_file() and shipped.is_file() and "/" not in str(ref):
        raise InputError(f"{kind} '{name}': config={ref} names both a file here and the shipped preset {ref}; write "
                         f"config=./{ref} for the file, or rename it")
    if not path.is_file():
        if not shipped.is_file():
            known = ", ".join(presets(name)) or "none"
            raise InputError(f"{kind} '{name}': config={ref} is neither a settings file nor a preset of {name} "
                             f"(presets: {known}); pass a file written by `asvctl tune` or a preset's name")
        path = shipped
    try:
        doc = read_json_file(path, f"settings file of {kind} '{name}'")
    except InputError as exc:
        raise InputError(f"{exc}; fix it, or pass a file written by `asvctl tune`") from None
    if isinstance(doc, dict) and doc.get("schema") == SETTINGS_SCHEMA:
        if doc.get("controller") not in (None, name):
            raise InputError(f"{path} holds settings of {kind} '{doc.get('controller')}', not of '{name}'; "
                             f"pass it to {doc.get('controller')}")
        doc = doc.get("settings")
    if not isinstance(doc, dict):
        raise InputError(f"{kind} '{name}': {path} must hold a JSON object of settings (e.g. {{\"kp\": [1, 1, 2]}}, "
                         "or the best.json `asvctl tune` writes)")
    return doc


def label(obj) -> str:
    """How a user names this plug-in object: ``module:Class``, ``file.py:Class`` for one loaded from a file, the
    registered name for asvctl's own."""
    import os

    module = type(obj).__module__
    if module.split(".")[0] == "asvctl":
        return str(getattr(obj, "name", "") or type(obj).__name__)
    if module.startswith("asvctl_user_"):
        path = getattr(sys.modules.get(module), "__file__", None) or module
        module = os.path.basename(path)
    return f"{module}:{type(obj).__name__}"


def spec_settings_file(spec) -> str | None:
    """The settings file a spec reads (``NAME:config=FILE``), None when it names none or a shipped preset."""
    if not isinstance(spec, str) or not spec.strip():
        return None
    try:
        value = parse_spec(spec)[1].get("config")
    except InputError:
        return None
    return str(value) if isinstance(value, str) and Path(value).exists() else None


def spec_file(spec) -> str | None:
    """The user's file a spec names (``path/to/file.py:Class:k=v`` -> ``path/to/file.py``), None for others."""
    if not isinstance(spec, str) or not spec.strip():
        return None
    try:
        name = parse_spec(spec)[0]
    except InputError:
        return None
    module, sep, _ = name.partition(":")
    if module.endswith(".py"):
        return module
    if not sep or not module:
        return None
    try:  # package.module:Class: the file it imports from (found without running it, unless a parent package)
        found = importlib.util.find_spec(module)
    except (ImportError, ValueError, AttributeError):
        return None
    return found.origin if found is not None and found.origin and found.origin.endswith(".py") else None
