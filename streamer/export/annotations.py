"""Annotations → JSON, CSV and ELAN (``.eaf``).

Levels (:data:`streamer.export.session.LEVELS`): ``truth_unit`` (ground truth of a synthetic
session or a labelled clip), ``action_unit`` (final labels with their posteriors),
``behaviour_unit`` (when a source has them) and ``primitive`` (per limb: the primitive number
of every closed segment). Times are seconds from the session's frame 0, frames are
``[start, end)``.

ELAN: ``TIME_UNITS`` milliseconds, one tier per level (``truth units``, ``action units``, …) and
for primitives one tier per limb (``primitives left_arm``, … — a tier's annotations may not
overlap, and the four limbs' primitives do), plus a symbolic-association child tier
``action units posterior`` holding the label's posterior. An annotation that starts before the
previous one of its tier ends (labels sharing a boundary frame, as UTKinect's do) starts at
that end in the ELAN file; one overlapping it by more (a unit inside another) is put on a
second tier, ``truth units (2)``.
"""
from __future__ import annotations

import csv
import datetime as _dt
import io
import json
import xml.etree.ElementTree as ET

from streamer.export.mocap import stated_fps
from streamer.export.session import Interval, Session

_TIER = {"truth_unit": "truth units", "action_unit": "action units", "behaviour_unit": "behaviour units",
         "primitive": "primitives"}
CSV_COLUMNS = ("level", "tier", "index", "start_frame", "end_frame", "start_s", "end_s", "label", "score",
               "posterior")


def _row(i: Interval) -> dict:
    return {"tier": i.tier, "index": i.index, "start_frame": i.start_frame, "end_frame": i.end_frame,
            "start_s": round(i.start_s, 6), "end_s": round(i.end_s, 6), "label": i.label,
            **({"posterior": i.posterior} if i.posterior else {})}


def annotations_json(s: Session) -> str:
    """``{"format", "version", "source", "fps", "t0_ns", "n_frames", "levels": {level: [rows]}}``."""
    doc = {"format": "streamer-annotations", "version": 1, "source": s.source, "fps": stated_fps(s.fps), "t0_ns": s.t0_ns,
           "n_frames": s.n_frames, "levels": {lv: [_row(i) for i in s.level(lv)] for lv in s.levels()}}
    return json.dumps(doc, indent=1) + "\n"


def annotations_csv(s: Session) -> str:
    """One row per interval (:data:`CSV_COLUMNS`); ``score`` = posterior of the label,
    ``posterior`` = ``class=p`` pairs by decreasing p, ``;``-separated."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for lv in s.levels():
        for i in s.level(lv):
            post = ";".join(f"{c}={p:.6g}" for c, p in sorted(i.posterior.items(), key=lambda kv: -kv[1]))
            sc = i.score
            w.writerow([lv, i.tier, i.index, i.start_frame, i.end_frame, f"{i.start_s:.6f}", f"{i.end_s:.6f}", i.label,
                        "" if sc is None else f"{sc:.6g}", post])
    return out.getvalue()


def _tiers(s: Session) -> list[tuple[str, list[Interval]]]:
    out = []
    for lv in s.levels():
        rows = s.level(lv)
        if lv == "primitive":
            for limb in dict.fromkeys(i.tier for i in rows):
                out += _lanes(f"primitives {limb}", [i for i in rows if i.tier == limb])
        else:
            out += _lanes(_TIER.get(lv, lv), rows)
    return out


def _lanes(name: str, rows: list[Interval]) -> list[tuple[str, list[Interval]]]:
    """``rows`` (by start) as ELAN tiers, whose annotations may not overlap: one sharing at most a
    boundary frame with the last of a tier joins it (and starts at that one's end), one
    overlapping more (a unit inside another) goes to the next tier, ``<name> (2)``, …"""
    lanes: list[list[Interval]] = []
    for i in rows:
        lane = next((ln for ln in lanes if ln[-1].end_frame <= i.start_frame + 1), None)
        if lane is None:
            lanes.append(lane := [])
        lane.append(i)
    return [(name if k == 0 else f"{name} ({k + 1})", ln) for k, ln in enumerate(lanes)]


def annotations_eaf(s: Session, media: str | None = None) -> str:
    """An ELAN 3.0 annotation document (see the module docstring)."""
    now = _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()
    doc = ET.Element("ANNOTATION_DOCUMENT", {
        "AUTHOR": "streamer", "DATE": now, "FORMAT": "3.0", "VERSION": "3.0",
        "xmlns:xsi": "http://www.w3.org/2001/XMLSchema-instance",
        "xsi:noNamespaceSchemaLocation": "http://www.mpi.nl/tools/elan/EAFv3.0.xsd"})
    head = ET.SubElement(doc, "HEADER", {"MEDIA_FILE": "", "TIME_UNITS": "milliseconds"})
    if media:
        ET.SubElement(head, "MEDIA_DESCRIPTOR", {"MEDIA_URL": media, "MIME_TYPE": "video/mp4"})
    order = ET.SubElement(doc, "TIME_ORDER")
    slots: dict[int, str] = {}

    def slot(sec: float) -> str:
        ms = max(0, int(round(sec * 1000.0)))
        if ms not in slots:
            slots[ms] = f"ts{len(slots) + 1}"
        return slots[ms]

    tiers, n = [], 0
    for name, rows in _tiers(s):
        tier = ET.Element("TIER", {"LINGUISTIC_TYPE_REF": "interval", "TIER_ID": name})
        post = ET.Element("TIER", {"LINGUISTIC_TYPE_REF": "posterior", "PARENT_REF": name,
                                   "TIER_ID": f"{name} posterior"})
        end = 0.0
        for i in rows:          # a tier's annotations may not overlap: one that starts before the last ends starts there
            a = max(0.0, i.start_s, end)
            b = end = max(i.end_s, a + 0.001)
            n += 1
            aid = f"a{n}"
            ann = ET.SubElement(ET.SubElement(tier, "ANNOTATION"), "ALIGNABLE_ANNOTATION", {
                "ANNOTATION_ID": aid, "TIME_SLOT_REF1": slot(a), "TIME_SLOT_REF2": slot(b)})
            ET.SubElement(ann, "ANNOTATION_VALUE").text = i.label
            if i.score is not None:
                n += 1
                ref = ET.SubElement(ET.SubElement(post, "ANNOTATION"), "REF_ANNOTATION", {
                    "ANNOTATION_ID": f"a{n}", "ANNOTATION_REF": aid})
                ET.SubElement(ref, "ANNOTATION_VALUE").text = f"{i.score:.4f}"
        tiers.append(tier)
        if len(post):
            tiers.append(post)
    ET.SubElement(head, "PROPERTY", {"NAME": "lastUsedAnnotationId"}).text = str(n)
    for ms, sid in sorted(slots.items()):
        ET.SubElement(order, "TIME_SLOT", {"TIME_SLOT_ID": sid, "TIME_VALUE": str(ms)})
    doc.extend(tiers)
    ET.SubElement(doc, "LINGUISTIC_TYPE", {"GRAPHIC_REFERENCES": "false", "LINGUISTIC_TYPE_ID": "interval",
                                           "TIME_ALIGNABLE": "true"})
    ET.SubElement(doc, "LINGUISTIC_TYPE", {"CONSTRAINTS": "Symbolic_Association", "GRAPHIC_REFERENCES": "false",
                                           "LINGUISTIC_TYPE_ID": "posterior", "TIME_ALIGNABLE": "false"})
    for st, desc in (("Time_Subdivision", "Time subdivision of parent annotation's time interval, no time gaps "
                      "allowed within this interval"),
                     ("Symbolic_Subdivision", "Symbolic subdivision of a parent annotation. Annotations refering to "
                      "the same parent are ordered"),
                     ("Symbolic_Association", "1-1 association with a parent annotation"),
                     ("Included_In", "Time alignable annotations within the parent annotation's time interval, gaps "
                      "are allowed")):
        ET.SubElement(doc, "CONSTRAINT", {"DESCRIPTION": desc, "STEREOTYPE": st})
    ET.indent(doc)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(doc, encoding="unicode") + "\n"
