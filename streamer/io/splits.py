"""Which clips ``streamer train`` / ``streamer evaluate`` use: subject splits and clip checks.

A split selects clips by their ``subject`` (clip file key), optionally by class and by file
name. On the command line::

    streamer train    --clips msr/ --subjects odd            # MSR cross-subject: s01 s03 … train
    streamer evaluate --clips msr/ --exclude-subjects odd    # … and s02 s04 … test
    streamer train    --clips msr/ --split configs/splits/msr-as1.toml           # its [train] part
    streamer evaluate --clips msr/ --split configs/splits/msr-as1.toml           # its [test] part
    streamer train    --clips msr/ --split configs/splits/msr-as1.toml --fold 2  # validation fold 2:
    streamer evaluate --clips msr/ --split configs/splits/msr-as1.toml --fold 2  # training subjects only

Subjects are written as in the clips (``s01``, ``bd``) or as numbers (``1`` = ``s01``), comma
separated, or ``odd`` / ``even`` (by the subject's number). A split file (TOML)::

    classes = ["bend", "forward_kick"]      # optional: only clips of these labels (single-action clips)
    exclude_clips = ["a13_s09_e03"]         # optional: clip file names (without .npz) left out
    [train]
    subjects = ["s01", "s03", "s05", "s07", "s09"]
    [test]
    subjects = ["s02", "s04", "s06", "s08", "s10"]

``--fold K`` (validation, 1-based) never touches the test part: fold K holds out the K-th
training subject (sorted) — ``train`` uses the other training subjects, ``evaluate`` only it
(leave-one-subject-out over the training subjects; see ``tools/eval_real.py --validation``).

Clips that cannot be used (unreadable, wrong shape, all NaN, all zeros, fewer than 2 frames
with joints: :func:`streamer.io.clips.clip_problem`) are skipped with one warning line per
reason; a split naming a subject or class that no clip has is an error naming what exists.
"""
from __future__ import annotations

import logging
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from streamer.errors import ConfigError, SchemaError
from streamer.io.clips import Clip, clip_problem, load_clip

log = logging.getLogger(__name__)

PARTS = ("train", "test")
NO_SUBJECT = ("(none: clips lack subject; import them with --subject, or --pattern '(?P<subject>…)' reading it "
              "from their paths)")


def _number(subject: str) -> int | None:
    m = re.fullmatch(r"[A-Za-z_-]*0*(\d+)", subject.strip())
    return int(m.group(1)) if m else None


def subject_matches(token: str, subject: str) -> bool:
    """``token`` names ``subject``: equal (case-insensitive), or equal numbers when one side is a
    bare number or both share their letters (``1`` = ``s1`` = ``s01``); ``odd`` / ``even``."""
    t, s = token.strip().lower(), subject.strip().lower()
    if t == s:
        return True
    n = _number(s)
    if t in ("odd", "even"):
        return n is not None and n % 2 == (t == "odd")
    tn = _number(t)
    if tn is None or n is None or tn != n:
        return False
    return t.isdigit() or re.sub(r"\d", "", t) == re.sub(r"\d", "", s)


def parse_subjects(text: str | list | None) -> tuple[str, ...] | None:
    """``"1,3,5"`` / ``"s01 s03"`` / ``["bd", "bk"]`` / ``"odd"`` → tokens (None = not given)."""
    if text is None:
        return None
    items = text if isinstance(text, list) else re.split(r"[,\s]+", str(text))
    out = tuple(str(x).strip() for x in items if str(x).strip())
    if not out:
        raise ConfigError(f"empty subject list {text!r}", "name subjects like 1,3,5 or s01,s03, or odd / even")
    return out


@dataclass
class Split:
    """A selection of clips (None = no restriction)."""

    subjects: tuple[str, ...] | None = None
    exclude_subjects: tuple[str, ...] = ()
    classes: tuple[str, ...] | None = None
    exclude_clips: tuple[str, ...] = ()
    source: str = "the command line"

    def keeps(self, clip: Clip) -> bool:
        s = clip.subject
        if self.subjects is not None and not any(subject_matches(t, s) for t in self.subjects):
            return False
        if any(subject_matches(t, s) for t in self.exclude_subjects):
            return False
        if self.classes is not None and not clip.is_continuous and clip.label not in self.classes:
            return False
        return Path(clip.path).name.removesuffix(".npz") not in self.exclude_clips


def load_split(path: str | Path, part: str, fold: int | None = None) -> Split:
    """The ``part`` ("train" or "test") of a split file; with ``fold`` K the K-th
    leave-one-subject-out fold of its training subjects ("train": the others, "test": the K-th)."""
    path = Path(path)
    if part not in PARTS:
        raise ValueError(part)
    try:
        raw = tomllib.loads(path.read_text())
    except OSError as e:
        raise ConfigError(f"split file {str(path)!r}: cannot read ({e.strerror})", "check the path") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"split file {path}: not valid TOML ({e})", "see streamer/io/splits.py") from None
    unknown = set(raw) - {"classes", "exclude_clips", "train", "test", "name", "description"}
    if unknown:
        raise ConfigError(f"split file {path}: unknown keys {sorted(unknown)}",
                          "use classes, exclude_clips, [train] subjects, [test] subjects")
    subs = {}
    for p in PARTS:
        tab = raw.get(p, {})
        if not isinstance(tab, dict) or not isinstance(tab.get("subjects", []), list):
            raise ConfigError(f"split file {path}: [{p}] needs subjects = [...]", "see streamer/io/splits.py")
        if other := sorted(set(tab) - {"subjects"}):
            raise ConfigError(f"split file {path}: [{p}] has unknown keys {other}",
                              f"[{p}] takes subjects = [...] only (e.g. subjects = [1, 3, 5])")
        subs[p] = parse_subjects(tab.get("subjects")) if tab.get("subjects") else None
    common = {"classes": tuple(raw["classes"]) if raw.get("classes") else None,
              "exclude_clips": tuple(raw.get("exclude_clips", ())), "source": f"split file {path}"}
    if fold is None:
        if subs[part] is None:
            raise ConfigError(f"split file {path}: no [{part}] subjects", f"add [{part}] subjects = [...]")
        return Split(subjects=subs[part], **common)
    train = subs["train"]
    if train is None:
        raise ConfigError(f"split file {path}: --fold needs [train] subjects", "add [train] subjects = [...]")
    ordered = sorted(train, key=lambda t: (_number(t) is None, _number(t) or 0, t))
    if not 1 <= fold <= len(ordered):
        raise ConfigError(f"--fold {fold}: {path} has {len(ordered)} training subjects",
                          f"use --fold 1..{len(ordered)}")
    held = ordered[fold - 1]
    if part == "train":
        return Split(subjects=tuple(t for t in ordered if t != held), **common)
    return Split(subjects=(held,), **common)


@dataclass
class Selection:
    """The usable clips and what was left out (reason → file names)."""

    clips: list[Clip]
    skipped: dict[str, list[str]] = field(default_factory=dict)
    not_selected: int = 0


def _check_names(split: Split, clips: list[Clip]) -> None:
    """A subject or class that the split names but no clip has is a typo or the wrong data set."""
    present = sorted({c.subject for c in clips})
    for t in (split.subjects or ()) + split.exclude_subjects:
        if not any(subject_matches(t, s) for s in present) and (t.lower() not in ("odd", "even")
                                                                or not any(_number(s) is not None for s in present)):
            raise ConfigError(f"{split.source}: subject {t!r} matches no clip" + (
                              " (odd / even go by a number in the subject)" if t.lower() in ("odd", "even") else ""),
                              f"subjects in these clips: {', '.join(present) or NO_SUBJECT}")
    if split.classes is not None:
        labels = {c.label for c in clips if not c.is_continuous} | {x for c in clips if c.is_continuous
                                                                   for x in c.segment_labels}
        bad = [c for c in split.classes if c not in labels]
        if bad:
            raise ConfigError(f"{split.source}: class {bad[0]!r} matches no clip label",
                              f"labels in these clips: {', '.join(sorted(labels))}")


def select_clips(paths: list[str], split: Split | None = None) -> Selection:
    """Load ``paths``, keep the clips ``split`` selects, skip unusable ones (one warning line per
    reason). Raises SchemaError when nothing usable is left."""
    loaded, sel = [], Selection([])
    for p in paths:
        try:
            loaded.append(load_clip(p))
        except SchemaError as e:
            sel.skipped.setdefault(f"unreadable ({e.problem.split(': ', 1)[-1]})", []).append(Path(p).name)
    if split is not None:
        _check_names(split, loaded)
    for c in loaded:
        if split is not None and not split.keeps(c):
            sel.not_selected += 1
            continue
        why = clip_problem(c)
        if why:
            sel.skipped.setdefault(why, []).append(Path(c.path).name)
            continue
        sel.clips.append(c)
    for why, names in sel.skipped.items():
        more = f" and {len(names) - 3} more" if len(names) > 3 else ""
        log.warning("skipped %d of %d clips: %s: %s%s", len(names), len(paths), why, ", ".join(names[:3]), more)
    if not sel.clips:
        reasons = "; ".join(f"{k}: {len(v)}" for k, v in sel.skipped.items())      # "1 frame with joints …: 2"
        raise SchemaError(f"no usable clips among {len(paths)} files" + (f" ({reasons})" if reasons else "")
                          + (f", {sel.not_selected} not in the split" if sel.not_selected else ""),
                          "check the clip paths and the subject split")
    return sel


def split_from_args(args, part: str) -> Split | None:
    """The Split of the ``--subjects`` / ``--exclude-subjects`` / ``--split`` / ``--fold``
    options of a command (:func:`streamer.commands._common.add_split`)."""
    if getattr(args, "split", None):
        sp = load_split(args.split, part, fold=getattr(args, "fold", None))
        if args.subjects or args.exclude_subjects:
            raise ConfigError("--split and --subjects / --exclude-subjects together",
                              "put the subjects in the split file, or drop --split")
        return sp
    if getattr(args, "fold", None) is not None:
        raise ConfigError("--fold without --split", "give the split file whose training subjects to fold")
    subj, excl = parse_subjects(args.subjects), parse_subjects(args.exclude_subjects)
    if subj is None and excl is None:
        return None
    return Split(subjects=subj, exclude_subjects=excl or ())
