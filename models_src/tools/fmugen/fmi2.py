"""FMI 2.0 modelDescription.xml, and the XML writing the FMI 3.0 one (fmi3.py) shares with it."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from .capabilities import LOG_CATEGORIES, Build, model_build
from .spec import DISPLAY_UNITS, INDEPENDENT, UNITS, Model, Scalar, source_files

# FMI 2.0 section 2.2.8: the knowns of <Outputs> and <Derivatives> (the independent variable too, but
# none is declared, so every unknown depends on it without saying so).
FMI2_OUTPUT_KNOWNS = ("input", "state")
# Both versions' generationTool: the name the generator had as one file, kept so that the files it
# writes stayed byte for byte what they were when it became a package.
GENERATION_TOOL = "MRobot models_src/tools/fmugen.py"


def xml_value(x) -> str:
    """An attribute's text: booleans as XML Schema spells them, floats exactly (repr)."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, float):
        return repr(x)
    return str(x)


def xml_element(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    """A child element; attributes keep the order given, None values are left out."""
    return ET.SubElement(parent, tag, {k: xml_value(v) for k, v in attrs.items() if v is not None})


def initial(s: Scalar) -> str | None:
    """The initial attribute to write: parameters are exact, which is the default FMI 2.0 gives them."""
    if s.causality in ("output", "local", "calculatedParameter"):
        return "calculated"
    return None


def xml_document(root: ET.Element) -> str:
    """The text of an XML file: declaration, then ``root`` indented by two spaces."""
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def log_categories(root: ET.Element, prefix: str) -> None:
    """<LogCategories>: capabilities.LOG_CATEGORIES, the status names spelt with the FMI version's ``prefix``."""
    categories = xml_element(root, "LogCategories")
    for category in LOG_CATEGORIES:
        xml_element(
            categories, "Category", name=category.name, description=category.description.replace("fmi2", prefix)
        )


def default_experiment(root: ET.Element, model: Model) -> None:
    if model.default_experiment:
        xml_element(root, "DefaultExperiment", **{k: float(v) for k, v in model.default_experiment.items()})


def _index_of(model: Model) -> dict:
    return {s.name: k + 1 for k, s in enumerate(model.scalars)}


def _source_files(parent: ET.Element, model: Model) -> None:
    files = xml_element(parent, "SourceFiles")
    for path in source_files(model):
        xml_element(files, "File", name=path.name)


def interface_elements(root: ET.Element, build: Build) -> list[ET.Element]:
    """The build's interface elements, each with its capability flags (capabilities.FLAGS)."""
    return [xml_element(root, tag, modelIdentifier=build.model, **build.flags(tag)) for tag in build.interfaces]


def unit_definitions(root: ET.Element, model: Model, extra_units: tuple[str, ...] = ()) -> None:
    units = xml_element(root, "UnitDefinitions")
    for name in sorted({s.unit for s in model.scalars if s.unit} | set(extra_units)):
        unit = xml_element(units, "Unit", name=name)
        xml_element(unit, "BaseUnit", **UNITS[name])
        for display, factor in DISPLAY_UNITS.get(name, []):
            xml_element(unit, "DisplayUnit", name=display, factor=factor)


def bound(s: Scalar, x):
    return int(x) if s.type == "Integer" else x


def _scalar_variable(parent: ET.Element, k: int, s: Scalar, index_of: dict) -> None:
    parent.append(ET.Comment(f" index {k} "))
    sv = xml_element(
        parent,
        "ScalarVariable",
        name=s.name,
        valueReference=s.vr,
        causality=s.causality,
        variability=s.variability,
        initial=initial(s),
        description=s.description,
    )
    is_real_with_unit = s.type == "Real" and bool(s.unit)
    display = DISPLAY_UNITS.get(s.unit or "") if is_real_with_unit else None
    low = bound(s, s.min) if s.min is not None else (0.0 if s.positive else None)
    xml_element(
        sv,
        s.type,
        unit=s.unit if is_real_with_unit else None,
        displayUnit=display[0][0] if display else None,
        min=low,
        max=bound(s, s.max) if s.max is not None else None,
        start=s.start,
        derivative=index_of[s.derivative_of] if s.derivative_of else None,
    )


def model_description(model: Model, token: str) -> str:
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "2.0",
            "modelName": model.name,
            "guid": token,
            "description": model.description,
            "generationTool": GENERATION_TOOL,
            "variableNamingConvention": "structured",
            "numberOfEventIndicators": str(len(model.event_indicators)),
        },
    )
    for interface in interface_elements(root, model_build(model, 2)):
        _source_files(interface, model)
    unit_definitions(root, model)
    log_categories(root, "fmi2")
    default_experiment(root, model)
    variables = xml_element(root, "ModelVariables")
    index_of = _index_of(model)
    for k, s in enumerate(model.scalars):
        _scalar_variable(variables, k + 1, s, index_of)
    model_structure(root, model)
    return xml_document(root)


def _unknown(parent: ET.Element, index: int, dependencies: list[tuple[str, str]] | None, index_of: dict) -> None:
    """One <Unknown>: dependencies in ascending index order (FMI 2.0), dependenciesKind only where a known
    enters in a particular way; no dependencies attribute at all means "every known"."""
    attrs = {"index": index}
    if dependencies is not None:
        ordered = sorted(dependencies, key=lambda d: index_of[d[0]])
        attrs["dependencies"] = " ".join(str(index_of[name]) for name, _ in ordered)
        if any(kind != "dependent" for _, kind in ordered):
            attrs["dependenciesKind"] = " ".join(kind for _, kind in ordered)
    xml_element(parent, "Unknown", **attrs)


def is_initial_unknown(s: Scalar) -> bool:
    """FMI 2.0 section 2.2.8 and FMI 3.0 section 2.4.8: outputs and continuous states and their
    derivatives that are calculated at initialization, and every calculated parameter."""
    if s.causality == "calculatedParameter":
        return True
    return (s.causality == "output" or s.is_state or s.derivative_of is not None) and initial(s) == "calculated"


def fmi2_depends_on(s: Scalar, by_name: dict) -> list[tuple[str, str]]:
    """The knowns of ``depends_on`` that FMI 2.0 has (FMI2_OUTPUT_KNOWNS): no parameter, no time."""
    return [
        (name, kind)
        for name, kind in s.depends_on
        if name != INDEPENDENT and (by_name[name].causality in FMI2_OUTPUT_KNOWNS or by_name[name].is_state)
    ]


def model_structure(root: ET.Element, model: Model) -> None:
    """<Outputs>: every output with its direct feedthrough (``depends_on``: inputs, and in Model
    Exchange the states). <Derivatives>: every state derivative with the inputs and states it is
    computed from. <InitialUnknowns>: see is_initial_unknown, in index order, with the inputs and
    parameters its initial value is computed from (``initial_depends_on``)."""
    index_of = _index_of(model)
    by_name = {s.name: s for s in model.scalars}
    structure = xml_element(root, "ModelStructure")
    outputs = xml_element(structure, "Outputs")
    for s in model.scalars:
        if s.causality == "output":
            _unknown(outputs, index_of[s.name], fmi2_depends_on(s, by_name), index_of)
    if model.derivatives:
        derivatives = xml_element(structure, "Derivatives")
        for s in model.derivatives:
            _unknown(derivatives, index_of[s.name], fmi2_depends_on(s, by_name), index_of)
    initial = xml_element(structure, "InitialUnknowns")
    for s in model.scalars:
        if is_initial_unknown(s):
            _unknown(initial, index_of[s.name], s.initial_depends_on, index_of)
