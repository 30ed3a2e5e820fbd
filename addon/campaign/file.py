"""Campaign files: many surveys in one TOML file, checked whole before any work.

    [defaults]                 # any thermal_batch.py option, by its flag name without dashes
    palette = "iron"
    emissivity = 0.93
    alarm = ["dewpoint:20:50"] # repeatable flags: a list
    viewer = true              # store_true flags: a boolean

    [[survey]]                 # one table per survey: name, cameras, mesh (images optional)
    name = "north-wing"        # the survey's folder: DIR/<name>/
    cameras = "north/sparse/0"
    images = "north/tir"
    mesh = "north/mesh.ply"
    emissivity = 0.95          # overrides [defaults]

Paths are relative to the campaign file. ``load_campaign`` checks everything before any
work: the keys and their types, the survey names (unique, usable as one folder name), that
the input paths exist, and what the batch itself would refuse: each survey's batch command
line is parsed with the batch's parser and its options go through the batch's own checks
(addon.batch_flags: ``job_options``, ``JobOptions.check(FLAGS)``, the rig and validation
limits, ``checked``). Every problem is collected into one CampaignError, one line each.
No bpy.
"""

from __future__ import annotations

import argparse
import os
import re
import tomllib
from dataclasses import dataclass, field

from .. import batch_flags, limits
from ..errors import SurveyError

#: Batch options that name an input that must exist (dest names).
INPUT_PATHS = ("cameras", "image_list", "images", "mesh", "control", "rig", "thermal_cameras",
               "times", "visible_images", "observations", "masks", "dji_sdk", "materials",
               "roi", "points")
#: Batch options that name a file the batch writes: resolved, not required to exist.
OUTPUT_PATHS = ("estimate_rig",)
#: Set by the campaign itself, not by the file.
RESERVED = ("out",)
REQUIRED = ("name", "cameras", "mesh")
#: Files of the campaign itself in DIR: no survey may take their names.
CAMPAIGN_FILES = ("campaign.json", "campaign.csv", "campaign.html")


class CampaignError(ValueError):
    """Every problem of a campaign file; ``problems``: one line each."""

    def __init__(self, path: str, problems: list[str]):
        self.path = path
        self.problems = list(problems)
        super().__init__(f"{path}: {len(self.problems)} problem(s):\n" +
                         "\n".join(self.problems))


@dataclass
class Survey:
    name: str
    argv: list[str]                       # the batch command line a worker will run
    out: str                              # DIR/<name>
    inputs: list[str] = field(default_factory=list)   # the input paths argv names


@dataclass
class Campaign:
    path: str
    out: str
    surveys: list[Survey] = field(default_factory=list)


class _ArgError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _ArgError(message)


def _parser() -> argparse.ArgumentParser:
    ap = batch_flags.parser()
    ap.__class__ = _Parser                 # errors raised, not printed + exit
    return ap


def _actions(ap) -> dict:
    return {a.dest: a for a in ap._actions if a.option_strings and a.dest != "help"}


def _kind(a) -> str:
    if a.nargs == 0 and a.const is True:               # action="store_true"
        return "bool"
    if type(a).__name__ == "_AppendAction":           # action="append" (repeatable)
        return "list"
    if isinstance(a.nargs, int):
        return f"numbers{a.nargs}"
    if a.nargs == "?":
        return "bool-or-str"
    if a.type is float:
        return "number"
    if a.type is int or a.type is batch_flags.views_arg:
        return "int"
    return "str"


_WANT = {"bool": "true or false", "list": "a list of strings", "number": "a number",
         "int": "a whole number", "str": "a string", "bool-or-str": "true or a path string"}


def _tokens(a, kind: str, value):
    """The argv tokens of one option, or a message why the TOML value has the wrong type."""
    flag = a.option_strings[0]
    num = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)  # noqa: E731
    if kind == "bool":
        if not isinstance(value, bool):
            return None, f"must be {_WANT[kind]}, not {value!r}"
        return ([flag] if value else []), None
    if kind == "list":
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            return None, f"must be {_WANT[kind]}, not {value!r}"
        return [t for v in value for t in (flag, v)], None
    if kind.startswith("numbers"):
        n = int(kind[7:])
        if not isinstance(value, list) or len(value) != n or not all(num(v) for v in value):
            return None, f"must be a list of {n} numbers, not {value!r}"
        return [flag, *(repr(float(v)) for v in value)], None
    if kind == "bool-or-str":
        if value is True:
            return [flag], None
        if value is False:
            return [], None
        if not isinstance(value, str):
            return None, f"must be {_WANT[kind]}, not {value!r}"
        return [flag, value], None
    if kind == "number":
        if not num(value):
            return None, f"must be {_WANT[kind]}, not {value!r}"
        return [flag, repr(float(value))], None
    if kind == "int":
        if not isinstance(value, int) or isinstance(value, bool):
            return None, f"must be {_WANT[kind]}, not {value!r}"
        return [flag, str(value)], None
    if not isinstance(value, str):
        return None, f"must be {_WANT[kind]}, not {value!r}"
    return [flag, value], None


def _name_problem(name) -> str | None:
    if not isinstance(name, str) or not name.strip():
        return "must be a non-empty string (the survey's folder name)"
    if "/" in name or "\\" in name or (os.altsep and os.altsep in name) or "\0" in name:
        return f"'{name}' has a path separator: it becomes the folder DIR/<name>/"
    if name in (".", "..") or ".." in name:
        return f"'{name}' has '..': it becomes the folder DIR/<name>/"
    if name != name.strip():
        return f"'{name}' begins or ends with a space"
    if name.casefold() in CAMPAIGN_FILES or name.startswith("."):
        return f"'{name}' is taken by the campaign's own files in DIR (or hidden)"
    return None


def _flag_keys(message: str, flags: dict) -> list[str]:
    """The batch flags a message names, as their dests, in order."""
    out = []
    for m in re.finditer(r"--[a-z][a-z0-9-]*", message):
        d = flags.get(m.group(0))
        if d and d not in out:
            out.append(d)
    return out


def _flag_key(message: str, flags: dict) -> str | None:
    """The first batch flag a message names, as its dest."""
    keys = _flag_keys(message, flags)
    return keys[0] if keys else None


def _options(table: dict, where: str, actions: dict, base: str, problems: list) -> dict:
    """{dest: (key as written, argv tokens)} of a [defaults] or [[survey]] table; paths
    resolved against ``base``; problems appended."""
    out, seen = {}, {}
    for key, value in table.items():
        dest = key.replace("-", "_")
        if dest == "name":
            continue
        if dest in seen:
            problems.append(f"{where}: key '{key}': given twice (also as '{seen[dest]}')")
            continue
        seen[dest] = key
        if dest in RESERVED:
            problems.append(f"{where}: key '{key}': set by the campaign (DIR/<name>), "
                            "not by the file")
            continue
        a = actions.get(dest)
        if a is None:
            problems.append(f"{where}: key '{key}': unknown key (not a thermal_batch.py "
                            "option)")
            continue
        toks, why = _tokens(a, _kind(a), value)
        if why:
            problems.append(f"{where}: key '{key}': {why}")
            continue
        if dest in INPUT_PATHS + OUTPUT_PATHS and len(toks) == 2:
            p = toks[1] if os.path.isabs(toks[1]) else os.path.join(base, toks[1])
            p = os.path.normpath(p)
            if dest in INPUT_PATHS and not os.path.exists(p):
                problems.append(f"{where}: key '{key}': {p} does not exist")
                continue
            toks = [toks[0], p]
        out[dest] = (key, toks)
    return out


def _isolated(ap, base_argv: list, toks: list) -> None:
    """The batch's value checks of one option alone: SurveyError / _ArgError or None."""
    args = ap.parse_args(base_argv + toks)
    batch_flags.job_options(args).check(batch_flags.FLAGS)
    for k in batch_flags.RIG_LIMITS:
        if getattr(args, k) is not None:
            limits.check(k, getattr(args, k), batch_flags.FLAGS)


def _whole(ap, argv: list) -> None:
    """The checks thermal_batch.py makes before reading the survey (batch_flags.checked)."""
    batch_flags.checked(ap.parse_args(argv))


def load_campaign(path: str, out: str | None = None) -> Campaign:
    """The campaign file at ``path`` checked whole, its surveys' batch argv writing under
    ``out`` (the script's --out; default: <file name without .toml>-out beside the file);
    CampaignError listing every problem. Reads only: nothing is written."""
    path = os.path.abspath(path)
    out = os.path.abspath(out if out is not None else os.path.splitext(path)[0] + "-out")
    base = os.path.dirname(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as e:
        raise CampaignError(path, [f"cannot read the file: {e.strerror or e}"]) from None
    except tomllib.TOMLDecodeError as e:
        raise CampaignError(path, [f"not valid TOML: {e}"]) from None
    ap = _parser()
    actions = _actions(ap)
    flags = {s: a.dest for a in actions.values() for s in a.option_strings}
    problems: list[str] = []
    for key in data:
        if key not in ("defaults", "survey"):
            problems.append(f"campaign: key '{key}': unknown key (use [defaults] and "
                            "[[survey]] tables)")
    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict):
        problems.append("campaign: key 'defaults': must be a table [defaults]")
        defaults = {}
    if "name" in defaults:
        problems.append("defaults: key 'name': each survey has its own name")
    dflt = _options(defaults, "defaults", actions, base, problems)
    surveys_raw = data.get("survey", [])
    if not isinstance(surveys_raw, list) or not all(isinstance(s, dict) for s in surveys_raw):
        problems.append("campaign: key 'survey': must be [[survey]] tables")
        surveys_raw = []
    if not surveys_raw:
        problems.append("campaign: no [[survey]] table: nothing to run")
    names: dict[str, str] = {}
    surveys = []
    for i, table in enumerate(surveys_raw, 1):
        name = table.get("name")
        where = f"survey '{name}'" if isinstance(name, str) else f"survey #{i}"
        if "name" not in table:
            problems.append(f"{where}: key 'name': missing")
        else:
            why = _name_problem(name)
            if why:
                problems.append(f"{where}: key 'name': {why}")
            elif name.casefold() in names:
                problems.append(f"{where}: key 'name': duplicate of survey "
                                f"'{names[name.casefold()]}' (each survey has its own "
                                "folder DIR/<name>/)")
            else:
                names[name.casefold()] = name
        own = _options(table, where, actions, base, problems)
        opts = {**dflt, **own}
        for k in REQUIRED[1:]:
            if k not in opts and not any(k == t.replace("-", "_") for t in table):
                problems.append(f"{where}: key '{k}': missing")
        complete = all(k in opts for k in REQUIRED[1:])
        sout = os.path.join(out, name if isinstance(name, str) else f"survey-{i}")
        head = [t for k in REQUIRED[1:]
                for t in (opts[k][1] if k in opts else [f"--{k}", os.devnull])] + ["--out", sout]
        argv = head + [t for d, (_, toks) in opts.items() if d not in REQUIRED for t in toks]
        src = {d: (f"'{key}'" if d in own else f"'{key}' (from [defaults])")
               for d, (key, _) in opts.items()}
        bad = set()
        for d, (key, toks) in opts.items():
            if d in REQUIRED:
                continue
            try:
                _isolated(ap, head, toks)
            except (_ArgError, SurveyError) as e:
                msg = str(e)
                named = _flag_keys(msg, flags) if isinstance(e, SurveyError) else [d]
                if set(named) <= {d}:         # else a combination: the whole check's
                    problems.append(f"{where}: key {src[d]}: {msg}")
                    bad.add(d)
        # the combinations, over the options that passed alone (the others are reported)
        ok = head + [t for d, (_, toks) in opts.items() if d not in REQUIRED and d not in bad
                     for t in toks]
        if not complete:
            continue
        try:
            _whole(ap, ok)
        except (_ArgError, SurveyError) as e:
            msg = str(e)
            d = _flag_key(msg, flags)
            problems.append(f"{where}: " + (f"key {src[d]}: " if d in src else "") + msg)
        inputs = [toks[1] for d, (_, toks) in opts.items() if d in INPUT_PATHS and len(toks) == 2]
        surveys.append(Survey(name, argv, sout, inputs))
    if problems:
        raise CampaignError(path, problems)
    return Campaign(path, out, surveys)
