"""The scenario-file reference, generated from the schema itself: every key, its type, allowed values, default and doc.

Each table of a scenario is a frozen dataclass (:mod:`hybrid_transport.config.scenario`,
:mod:`hybrid_transport.config.schema`); its fields are the keys, their annotations the types, their ``bounded`` and
``one_of`` metadata the allowed values, their defaults the defaults and the ``#:`` comment above a field its doc.
:func:`scenario_reference` walks those declarations (and the nested tables declared elsewhere: the sensor models,
the safety zones, the command-filter chain's ``CONFIG_SCHEMA``, the safety filter's options, the object catalog's
entry format, the procedural family's members) and writes one Markdown page, so the page cannot drift from what the
loader accepts. The controllers' option tables live above this layer (:mod:`controllers`); the caller passes them in
(``controller_options``): ``python -m controllers.reference`` writes the page with them, and
``tests/test_docs_reference.py`` checks that the committed ``docs/scenario-reference.md`` is what it writes now.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import math
import re
import textwrap
import typing
from collections.abc import Mapping
from typing import Any

from hybrid_transport.config import scenario as scenario_module
from hybrid_transport.config.schema import describe, interval

#: the page's path in the repository
PAGE = "docs/scenario-reference.md"


def field_docs(cls: type) -> dict[str, str]:
    """``{field: doc}`` from the ``#:`` comment lines right above each field in ``cls``'s source (and its bases')."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if klass is object or not dataclasses.is_dataclass(klass):
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        lines = source.splitlines()
        tree = ast.parse(source)
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node in body:
            if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
                continue
            comment: list[str] = []
            row = node.lineno - 2
            while row >= 0 and lines[row].strip().startswith("#:"):
                comment.insert(0, lines[row].strip()[2:].strip())
                row -= 1
            if comment:
                docs[node.target.id] = " ".join(comment)
    return docs


def google_attributes(doc: str) -> dict[str, str]:
    """``{name: text}`` of a Google-style ``Attributes:`` section of a docstring."""
    found: dict[str, str] = {}
    inside, current = False, None
    for line in inspect.cleandoc(doc or "").splitlines():
        if line.strip() == "Attributes:":
            inside = True
            continue
        if not inside:
            continue
        if not line.strip():
            break
        match = re.match(r"^\s{4}(\w+): (.*)$", line)
        if match:
            current = match.group(1)
            found[current] = match.group(2).strip()
        elif current and line.startswith("        "):
            found[current] += " " + line.strip()
    return found


_ROLE = re.compile(r":(?:mod|func|class|data|meth|attr|math|obj):`~?([^`]+)`")


def plain(text: str) -> str:
    """Docstring text as Markdown: Sphinx roles and double backticks become code spans; table-safe."""
    text = _ROLE.sub(lambda m: f"`{m.group(1)}`", text)
    text = text.replace("``", "`").replace("\\\\", "\\")
    return " ".join(text.split()).replace("|", "\\|")


def class_doc(cls: type) -> str:
    """The first paragraph of ``cls``'s own docstring (a dataclass without one gets its generated signature: none)."""
    doc = cls.__dict__.get("__doc__") or ""
    if not doc or doc.startswith(cls.__name__ + "("):
        return ""
    paragraphs = inspect.cleandoc(doc).split("\n\n")
    kept = [p for p in paragraphs if not p.strip().startswith("Attributes:") and not p.rstrip().endswith("::")]
    return "\n\n".join(plain(p) for p in kept)


def toml_value(value: Any) -> str:
    """A default as a TOML literal (a tuple as a list, ``true``/``false``, quoted strings, ``inf``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '""' if value == "" else f'"{value}"'
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{}" if not value else "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + " }"
    return repr(value)


def allowed(metadata: Mapping[str, Any]) -> str:
    """The allowed values of a field's metadata, in words."""
    parts = []
    if "choices" in metadata:
        parts.append("one of " + ", ".join(f"`{toml_value(c)}`" for c in metadata["choices"]))
    if "range" in metadata:
        parts.append(f"`{interval(metadata['range'])}`" + (" each" if metadata.get("per_entry") else ""))
    if "length" in metadata:
        parts.append(f"exactly {metadata['length']} entries")
    if metadata.get("file_path"):
        parts.append("a file; a relative path is taken from the scenario file's folder")
    return "; ".join(parts)


def default_text(field: dataclasses.Field) -> str:
    """A field's default as TOML, ``required`` without one, or ``computed`` for a default made at load time."""
    if field.default is not dataclasses.MISSING:
        return "not set" if field.default is None else f"`{toml_value(field.default)}`"
    if field.default_factory is not dataclasses.MISSING:
        if field.default_factory in (dict, list, tuple):
            return f"`{toml_value(field.default_factory())}`"
        return "computed when the file loads (see the description)"
    return "required"


def type_text(annotation: Any) -> str:
    """A field's type in words, without the ``None`` of an optional key."""
    return describe(annotation).replace("|", "or")


def field_rows(cls: type, *, keys: Mapping[str, Mapping[str, Any]] | None = None, prefix: str = "",
               controller: str = "", checked: Mapping[str, str] | None = None) -> list[str]:
    """Table rows ``| key | type | allowed | default | description |`` of dataclass ``cls``'s keys (``keys``, when
    given, lists the keys and replaces their metadata, as :func:`~hybrid_transport.config.schema.check_table`).
    ``checked`` adds, by key, the allowed values that a check outside the field's metadata enforces."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    names = list(keys) if keys is not None else list(fields)
    rows = []
    for name in names:
        if name not in fields:
            raise ValueError(f"key '{prefix}{name}' is listed as allowed but is not a field of {cls.__name__}")
        metadata = keys[name] if keys is not None else fields[name].metadata
        limits = "; ".join(part for part in (allowed(metadata), (checked or {}).get(name, "")) if part)
        doc = key_doc(cls, name, f"{prefix}{name}", controller)
        rows.append(f"| `{prefix}{name}` | {type_text(hints[name])} | {limits or '-'} | "
                    f"{default_text(fields[name])} | {plain(doc)} |")
    return rows


def _choices(values: Any) -> str:
    return "one of " + ", ".join(f"`{toml_value(v)}`" for v in values)


#: descriptions of the keys whose declaration carries no ``#:`` comment, by key path (a controller's option as
#: ``CONTROLLER:key``); the generator refuses to write a key with no description from either place
KEY_DOCS = {
    "objects.names": "the objects the episodes use, each evaluated over its own trials: catalog names or "
                     "`[objects.inline.NAME]` entries; each once, at most 64",
    "family.share": "share of the episodes that draw their object from the family's pool",
    "family.ballast_x": "the ballast's place along x, in units of the main bar's half length",
    "family.margin": "an instance whose scaled shape signature lies within this of an excluded object's is redrawn",
    "family.pool_size": "instances drawn into the pool when an environment is built",
    "family.seed": "seed of the pool's draw",
    "randomization.table_height": "m: the table's height",
    "randomization.friction": "the object's friction coefficient",
    "randomization.servo_kp": "factor on each servo's nominal position gain",
    "randomization.servo_kv": "factor on each servo's nominal velocity gain",
    "randomization.joint_damping": "factor on each joint's nominal damping",
    "task.goal": "m: the goal of the object's centre, [x, y, z] in the world frame; z in (0, 1.2], both bases on "
                 "the floor, above the table",
    "task.success_radius": "m: an episode succeeds when the object ends closer than this to the goal",
    "task.episode_seconds": "s: episode length; at least the control steps in which the arm raises the object by "
                            "`task.lift_height`",
    "sim.timestep": "s: the physics step",
    "sim.control_period": "s: the control period, a whole multiple of `sim.timestep`, at most 100 physics steps",
    "sim.num_envs": "environments stepped in one batch; at most 64 per CPU of this machine",
    "sensors.force": "the table `[sensors.force]` (below)",
    "sensors.motion_capture": "the table `[sensors.motion_capture]` (below)",
    "sensors.force.enabled": "run the force-sensor model (off: the observation reads the simulated forces)",
    "sensors.motion_capture.enabled": "run the motion-capture model (off: the observation reads the simulated poses)",
    "rewards.reach": "weight of the reaching term",
    "rewards.grasp": "weight of the grasp term",
    "rewards.grasp_team": "weight of the team-grasp term",
    "rewards.track": "weight of the goal-tracking term",
    "rewards.ori": "weight of the object-orientation term",
    "safety_filter.enabled": "pass every command through the safety-filter QP",
    "safety_filter.solver": "solver of the filter's general QP",
    "command_filters.enabled": "run the command-filter chain, the zones and the emergency stop",
    "command_filters.zones.ZONE.slow": "m (for `grasp_drift`: m of drift): the slow-down zone's distance",
    "command_filters.zones.ZONE.stop": "m (for `grasp_drift`: m of drift, latching the emergency stop): the stop "
                                       "zone's distance",
    "command_filters.zones.ZONE.slowdown_ratio": "factor on the commands in the slow-down zone",
    "controller.name": "the controller `run` uses when `--controller` is not given",
    "evaluation.trials": "episodes per object",
    "evaluation.seed": "episode seed of the first object; object j (its place in `objects.names`) gets `seed + "
                       "1009 j`, so every controller plays the same episodes",
    "output.video": "record MP4 videos of episodes",
    "output.video_episodes": "episodes recorded per controller",
    "scripted:orientation_weight": "weight of the end-effector orientation task in the IK QP",
    "scripted:posture_weight": "weight of the arm_flex posture task in the IK QP",
    "scripted:respect_joint_limits": "the controller's own QP keeps the joint position limits (false: it leaves "
                                     "them to the safety filter, as a learned policy does)",
    "scripted:solver": "QP solver of the controller's IK",
    "adaptive:tilt_tolerance": "rad: the object's tilt in the hand since the lift began that counts as a tilt",
    "mpc:position_weight": "weight of the end-effector position error",
    "mpc:orientation_weight": "weight of the end-effector orientation error",
    "mpc:effort_weight": "weight of the commands' size",
    "mpc:smoothness_weight": "weight of the commands' change from one period to the next",
    "mpc:slack_weight": "exact-penalty weight of the softened joint-limit rows' slack",
    "mpc:respect_joint_limits": "the plan keeps the arm joints within their limits (softened rows)",
    "random:seed": "seed of the random actions",
}


def key_doc(cls: type, name: str, path: str, controller: str = "") -> str:
    """The description of key ``name`` of ``cls`` (full path ``path``): its ``#:`` comment, else :data:`KEY_DOCS`
    (a controller's option also under the controller it inherits the option from)."""
    docs = {**field_docs(cls), **google_attributes(cls.__doc__ or "")}
    if name in docs:
        return docs[name]
    candidates = [path]
    if controller:
        candidates += [f"{controller}:{name}"] + [f"{base}:{name}" for base in ("scripted",)]
    for candidate in candidates:
        if candidate in KEY_DOCS:
            return KEY_DOCS[candidate]
    raise KeyError(f"scenario key {path!r} has no description: give its field a #: comment or add it to KEY_DOCS")


_HEADER = ["| key | type | allowed | default | description |", "| --- | --- | --- | --- | --- |"]


def table(rows: list[str]) -> list[str]:
    return [*_HEADER, *rows, ""]


#: the catalog entry's keys (``models/objects.toml`` and ``[objects.inline.NAME]``): type and meaning; the keys
#: themselves are checked against the catalog's own lists (:func:`_object_rows`), so a new field fails the test
#: until it is described here
OBJECT_FIELDS = {
    "split": ("a string", "what the object is for (Table I averages `seen` and `unseen`; `extra` widens a training "
                          "set)"),
    "description": ("a string", "free text, shown by `catalog`"),
    "grasp_points": ("a list of 2 [x, y, z] lists", "robot 0 (on the -x side) goes for the first, robot 1 for the "
                                                    "second; object frame, m"),
    "pieces": ("a list of piece tables", "the object as a union of convex pieces (below)"),
    "override": ("a boolean", "only in `[objects.inline.NAME]`: `true` lets an inline object replace the catalog "
                              "object of the same name (default `false`: refused)"),
}
PIECE_FIELDS = {
    "type": "the piece type",
    "pos": "[x, y, z] of the piece's bounding-box centre in the object frame (m); default [0, 0, 0]",
    "euler": "[rx, ry, rz], intrinsic xyz rotation (rad); default [0, 0, 0]",
    "size": "[lx, ly, lz], full extents (m)",
    "radius": "radius (m)",
    "length": "length along the piece's x (m; a cylinder's along its `axis`)",
    "axis": '`"x"`, `"y"` or `"z"`; default `"z"`',
    "sides": "number of sides, at least 3; one flat face at the bottom",
    "circumradius": "circumradius of the section (m)",
    "semi_axes": "[a_y, b_z] of the half ellipse, flat face down (m)",
    "segments": "facets of the curved side, at least 4",
    "points": "[[y, z], ...]: a convex polygon, its points in order round it once (m)",
}


def _object_rows() -> list[str]:
    from hybrid_transport.sim import object_catalog as catalog

    rows = []
    splits = ", ".join(f'`"{s}"`' for s in catalog.SPLITS)
    for name in sorted(catalog._OBJECT_FIELDS) + ["override"]:
        kind, doc = OBJECT_FIELDS[name]
        extra = f"one of {splits}" if name == "split" else "-"
        need = "required" if name in ("split", "grasp_points", "pieces") else "optional"
        rows.append(f"| `{name}` | {kind} | {extra} | {need} | {doc} |")
    lines = table(rows)
    lines += ["Piece types (every size in metres, full extents; each piece's own frame is the centre of its "
              "bounding box, and the extruded types lie in the y-z plane, extruded along x):", "",
              "| `type` | keys (besides the optional `pos`, `euler`) |", "| --- | --- |"]
    for kind in catalog.PIECE_TYPES:
        keys = ", ".join(f"`{k}`" for k in sorted(catalog._PIECE_FIELDS[kind]))
        lines.append(f"| `\"{kind}\"` | {keys} |")
    lines += ["", "| piece key | meaning |", "| --- | --- |"]
    every = sorted(set().union(*catalog._PIECE_FIELDS.values()) | catalog._PLACEMENT_FIELDS)
    lines += [f"| `{k}` | {PIECE_FIELDS[k]} |" for k in every]
    return [*lines, ""]


def _family_rows() -> list[str]:
    from hybrid_transport.sim.object_family import DEFAULT_BALLAST, DEFAULT_RANGES

    lines = ["Members and their parameters, with the default ranges (m, or as named) that `family.ranges` replaces "
             "and `family.weights` weighs (a member left out of `weights` weighs 1):", "",
             "| member | parameter | default range |", "| --- | --- | --- |"]
    for member, ranges in DEFAULT_RANGES.items():
        for key, bounds in ranges.items():
            lines.append(f"| `{member}` | `{key}` | `{toml_value(list(bounds))}` |")
    for key, bounds in DEFAULT_BALLAST.items():
        lines.append(f"| every member | `{key}` | `{toml_value(list(bounds))}` (`family.{key}`) |")
    return [*lines, ""]


def _chain_rows() -> list[str]:
    from hybrid_transport.deploy.command_filters.chain import CONFIG_SCHEMA

    lines = ["| key | type, allowed values and default |", "| --- | --- |"]
    for key, text in CONFIG_SCHEMA.items():
        where = "(the scenario's `sim.control_period`; not a scenario key)" if key == "dt" else ""
        lines.append(f"| `command_filters.chain.{key}` | {plain(text)} {where}".rstrip() + " |")
    return [*lines, ""]


def _section(title: str, cls: type | None, rows: list[str], intro: str = "") -> list[str]:
    lines = [f"## `[{title}]`", ""]
    doc = class_doc(cls) if cls is not None else ""
    for paragraph in (doc, intro):
        if paragraph:
            lines += [paragraph, ""]
    return lines + rows


def scenario_reference(controller_options: Mapping[str, type] | None = None) -> str:
    """The scenario-file reference as Markdown (the page :data:`PAGE`).

    ``controller_options`` maps each controller's name to its options dataclass (``controllers.registry``'s
    ``Options``); without it the controllers' tables are left out.
    """
    from hybrid_transport.deploy.safety_zones import ZONE_NAMES, Zone
    from hybrid_transport.deploy.sensor_models import ForceSensorConfig, MotionCaptureConfig
    from hybrid_transport.kinematics.safety_filter import SafetyFilterConfig

    sections = scenario_module._SECTIONS
    lines = [
        "# Scenario-file reference",
        "",
        "<!-- Generated from the schema by `python -m controllers.reference`; do not edit by hand: "
        "tests/test_docs_reference.py fails when this page differs from what the generator writes. -->",
        "",
        "A scenario file is TOML. Every table below is declared once in the code as a frozen dataclass "
        "(`hybrid_transport.config.scenario`), and this page is generated from those declarations: the keys, their "
        "types, the allowed values (`[lo, hi]`, `(lo, hi]` with an open lower bound, applied to every entry of a "
        "list), the defaults (what a key left out means) and the comment beside each key. Unknown keys, wrong types, "
        "non-finite numbers and values out of range are refused before anything runs, in one line naming the key. "
        "Cross-key rules (the goal within reach, the chain's latency, the sensors' rates, the machine's CPUs) are "
        "checked too; the descriptions name them where they apply. A key left out takes its default; `not set` is "
        "a key that may be left out (TOML has no null).",
        "",
        "## Top level",
        "",
        *table(["| `name` | a string | a printable name of at most 64 characters | `\"unnamed\"` | the scenario's "
                "name in results and messages |",
                "| `description` | a string | - | `\"\"` | free text |"]),
    ]
    checked = {
        "objects": {"names": "names of the catalog or of `[objects.inline.NAME]`",
                    "one_hot_shapes": "names of the catalog or of `[objects.inline.NAME]`"},
        "safety_filter": {"solver": _choices(scenario_module.SAFETY_SOLVERS)},
        "controller": {"name": _choices(controller_options)} if controller_options else {},
    }
    for name, cls in sections.items():
        rows = table(field_rows(cls, prefix=f"{name}.", checked=checked.get(name)))
        extra: list[str] = []
        if name == "objects":
            extra = ["### `[objects.inline.NAME]`", "",
                     "An object defined in the scenario itself, in the catalog's format (`models/objects.toml`). "
                     "`NAME` is the object's name, as `objects.names` refers to it; the entry is held to the same "
                     "grasp-geometry and plausibility rules as the shipped catalog.", "", *_object_rows()]
        elif name == "family":
            extra = ["### `family.weights` and `family.ranges`", "", *_family_rows()]
        elif name == "sensors":
            extra = ["### `[sensors.force]`", "", class_doc(ForceSensorConfig), "",
                     *table(field_rows(ForceSensorConfig, prefix="sensors.force.")),
                     "### `[sensors.motion_capture]`", "", class_doc(MotionCaptureConfig), "",
                     *table(field_rows(MotionCaptureConfig, prefix="sensors.motion_capture.")),
                     "Each sensor's `rate` is at most the physics rate, `1 / sim.timestep`.", ""]
        elif name == "safety_filter":
            extra = ["### `[safety_filter.options]`", "",
                     "Further fields of the filter's configuration (`SafetyFilterConfig`); only these keys are "
                     "allowed.", "",
                     *table(field_rows(SafetyFilterConfig, keys=scenario_module.SAFETY_FILTER_OPTIONS,
                                       prefix="safety_filter.options."))]
        elif name == "command_filters":
            zone_names = ", ".join(f"`{z}`" for z in ZONE_NAMES)
            extra = ["### `[command_filters.chain]`", "",
                     "The command-filter chain (nav2's velocity smoother): each filter is a sub-table "
                     "(`saturation`, `accel`, `lowpass`, `deadband`, `latency`, `watchdog`) and is checked even "
                     "when `command_filters.enabled` is false. A latency's `delay` plus `jitter` is at most 1 s; a "
                     "deadband lies below each component's velocity limit.", "", *_chain_rows(),
                     "### `[command_filters.zones.ZONE]`", "",
                     f"`ZONE` is one of {zone_names}. {class_doc(Zone)} For `table` and `bases` `stop` is at most "
                     "`slow`; for `grasp_drift` (a drift grows) at least `slow`.", "",
                     *table(field_rows(Zone, prefix="command_filters.zones.ZONE."))]
        elif name == "controller" and controller_options:
            extra = ["### Controller options", "",
                     "`controller.options` holds the options of the controller `controller.name`, and "
                     "`controller.options_for.NAME` those of controller `NAME` when `compare` or `run --controller` "
                     "runs it; each controller declares them:", ""]
            for controller, options in controller_options.items():
                extra += [f"#### `{controller}`", ""]
                doc = class_doc(options)
                extra += [doc, ""] if doc else []
                extra += table(field_rows(options, controller=controller))
        lines += _section(name, cls, rows + extra)
    return "\n".join(line.rstrip() for line in lines).rstrip() + "\n"
