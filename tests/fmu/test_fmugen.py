"""One source of truth per FMU: the built FMUs match their variables.toml, and the generated C is
reproducible from its scripts."""

from __future__ import annotations

import re
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from helpers import FMUS, ROOT, model_names
from helpers.capabilities import INTERFACE_TAGS, build_of_fmu, description_root
from models_src.tools.fmugen import c_code, fmi2, fmi3, pack, spec

# the models with an FMI 2.0 FMU, which these tests read (FMI 3.0 only: the FMI 3.0 tests at the end)
MODEL_DIRS = [ROOT / "models_src" / name for name in model_names(fmi_version=2)]


def built(model_dir: Path) -> Path:
    fmu = FMUS / f"{model_dir.name}.fmu"
    if not fmu.exists():
        pytest.fail(f"{fmu} was not built from {model_dir}")
    return fmu


@pytest.mark.parametrize("model_dir", MODEL_DIRS, ids=lambda p: p.name)
def test_model_description_matches_variables_toml(model_dir):
    model = spec.load_model(model_dir)
    md = read_model_description(built(model_dir))
    assert md.coSimulation.modelIdentifier == model.name
    assert len(md.modelVariables) == len(model.scalars)
    for var, s in zip(md.modelVariables, model.scalars):
        assert (var.name, var.type, var.valueReference, var.causality, var.variability) == (
            s.name,
            s.type,
            s.vr,
            s.causality,
            s.variability,
        )
        assert var.description == s.description
        if s.type == "Real":
            assert var.unit == s.unit
        if s.start is None:
            assert var.start is None
        elif s.type == "Real":
            assert float(var.start) == s.start
        elif s.type == "Boolean":
            assert str(var.start).lower() == str(bool(s.start)).lower()
        elif s.type == "Integer":
            assert int(var.start) == int(s.start)
        else:
            assert var.start == s.start


@pytest.mark.parametrize("model_dir", MODEL_DIRS, ids=lambda p: p.name)
def test_c_header_value_references_match_the_model_description(model_dir):
    """The binary's value references (from the shipped header) are the XML's."""
    with zipfile.ZipFile(built(model_dir)) as z:
        header = z.read("sources/variables.h").decode()
        xml = z.read("modelDescription.xml").decode()
    md = read_model_description(built(model_dir))
    first_vr = {}
    for var in md.modelVariables:
        first_vr.setdefault((var.type, var.name.split("[")[0]), var.valueReference)
    macros = {name: (int(vr), vtype) for name, vr, vtype in re.findall(r"#define VR_(\w+) (\d+)\s+/\* (\w+)", header)}
    assert macros, "no value references in the header"
    for (vtype, base), vr in first_vr.items():
        assert macros[c_code.c_ident(base)] == (vr, vtype), base
    guid = re.search(r'#define INSTANTIATION_TOKEN "([^"]+)"', header).group(1)
    assert f'guid="{guid}"' in xml


@pytest.mark.parametrize("model_dir", MODEL_DIRS, ids=lambda p: p.name)
def test_sources_in_the_fmu_are_the_ones_listed(model_dir):
    md = read_model_description(built(model_dir))
    with zipfile.ZipFile(built(model_dir)) as z:
        names = set(z.namelist())
    listed = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
    assert listed and all(f"sources/{f}" in names for f in listed)
    assert f"binaries/linux64/{model_dir.name}.so" in names


@pytest.mark.slow
def test_generated_dynamics_are_reproducible_from_the_derivation():
    script = ROOT / "models_src" / "mrobot" / "derive_dynamics.py"
    result = subprocess.run([sys.executable, str(script), "--check"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_guid_follows_the_content(tmp_path):
    """Same sources and flags give the same GUID; other build flags give another."""
    arm = ROOT / "models_src" / "MRobotArm"
    model = spec.load_model(arm)
    assert pack.instantiation_token(model, "Release") == pack.instantiation_token(model, "Release")
    assert pack.instantiation_token(model, "Release") != pack.instantiation_token(model, "Debug asan")


def test_the_guid_hashes_every_module_of_the_generator(monkeypatch):
    """Another generator may write other files from the same sources: every module of the package
    is an input of the token, not only the one that computes it."""
    read = []
    read_bytes = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda path: read.append(path.resolve()) or read_bytes(path))
    pack.instantiation_token(spec.load_model(ROOT / "models_src" / "MRobotArm"), "Release")
    modules = set(Path(pack.__file__).resolve().parent.glob("*.py"))
    assert len(modules) >= 8 and modules <= set(read)


@pytest.mark.parametrize(
    "variable, message",
    [
        ('name = "x"\ncausality = "parameter"\nvariability = "fixed"\nstart = 1.0\ndescription = "d"', "unit"),
        (
            'name = "x"\ncausality = "parameter"\nvariability = "fixed"\nunit = "furlong"\nstart = 1.0\n'
            'description = "d"',
            "furlong",
        ),
        ('name = "x"\ncausality = "output"\nunit = "m"\nstart = 1.0\ndescription = "d"', "no start"),
        ('name = "x"\ncausality = "input"\nunit = "m"\ndescription = "d"', "start value"),
        ('name = "x"\ncausality = "parameter"\nvariability = "fixed"\nunit = "m"\nstart = 1.0', "description"),
        (
            'name = "x"\ncausality = "parameter"\nvariability = "fixed"\nunit = "m"\nstart = "arm.nothing"\n'
            'description = "d"',
            "arm.nothing",
        ),
        ('name = "time"\ncausality = "input"\nunit = "s"\nstart = 0.0\ndescription = "d"', "independent variable"),
    ],
)
def test_a_bad_variable_spec_is_refused_naming_what_is_wrong(tmp_path, variable, message):
    (tmp_path / "variables.toml").write_text(f'[model]\nname = "T"\ndescription = "t"\n\n[[variable]]\n{variable}\n')
    with pytest.raises(spec.SpecError, match=message) as err:
        spec.load_model(tmp_path)
    assert "variables.toml" in str(err.value)


def _write_model(tmp_path: Path, output_keys: str) -> Path:
    """A model with a parameter, an array parameter, two inputs (Real, Integer) and one array output."""
    (tmp_path / "variables.toml").write_text(f"""[model]
name = "T"
description = "t"

[[variable]]
name = "k"
causality = "parameter"
variability = "fixed"
unit = "1"
start = 2.0
description = "gain"

[[variable]]
name = "x0"
size = 2
causality = "parameter"
variability = "fixed"
unit = "m"
start = 0.0
description = "start"

[[variable]]
name = "u"
causality = "input"
unit = "m"
start = 0.0
description = "input"

[[variable]]
name = "n"
type = "Integer"
causality = "input"
start = 0
description = "count"

[[variable]]
name = "y"
size = 2
causality = "output"
unit = "m"
description = "output"
{output_keys}
""")
    return tmp_path


def _structure(tmp_path: Path, output_keys: str):
    model = spec.load_model(_write_model(tmp_path, output_keys))
    root = ET.fromstring(fmi2.model_description(model, "{guid}"))
    return [[u.attrib for u in root.find(f"ModelStructure/{part}")] for part in ("Outputs", "InitialUnknowns")]


def test_declared_dependencies_become_the_model_structure(tmp_path):
    """Indices: k 1, x0 2-3, u 4, n 5, y 6-7; ascending order, dependenciesKind only where declared."""
    outputs, initial = _structure(
        tmp_path,
        """depends_on = [{ name = "u", kind = "fixed" }]
initial_depends_on = [["u", { name = "x0[1]", kind = "constant" }, "k"], ["x0[2]"]]""",
    )
    assert outputs == [
        {"index": "6", "dependencies": "4", "dependenciesKind": "fixed"},
        {"index": "7", "dependencies": "4", "dependenciesKind": "fixed"},
    ]
    assert initial == [
        {"index": "6", "dependencies": "1 2 4", "dependenciesKind": "dependent constant dependent"},
        {"index": "7", "dependencies": "3"},
    ]


def test_parameters_and_time_are_knowns_of_the_fmi3_output_only(tmp_path):
    """depends_on names the input u, the parameter k, an element of x0 and time. FMI 2.0's <Outputs>
    keep u (section 2.2.8: parameters are no knowns there, and no independent variable is declared);
    FMI 3.0's <Output> lists all four variables by value reference (time 0, k 1, x0 2, u 3; y 5) with
    their kinds."""
    keys = 'depends_on = ["u", "k", "x0[2]", { name = "time", kind = "constant" }]'
    model = spec.load_model(_write_model(tmp_path, keys))
    assert _structure(tmp_path, keys)[0] == [{"index": "6", "dependencies": "4"}, {"index": "7", "dependencies": "4"}]
    root = ET.fromstring(fmi3.model_description(model, "{token}"))
    assert [u.attrib for u in root.iter("Output")] == [
        {"valueReference": "5", "dependencies": "0 1 2 3", "dependenciesKind": "constant dependent dependent dependent"}
    ]


def _with_knowns(tmp_path: Path, table: str, output_keys: str) -> Path:
    path = _write_model(tmp_path, output_keys) / "variables.toml"
    path.write_text(path.read_text().replace("[model]", f"[knowns]\n{table}\n\n[model]", 1))
    return tmp_path


def test_a_knowns_group_stands_for_its_entries(tmp_path):
    """A "@g" entry is the [knowns] table's list g, in a flat list and in a list per element."""
    flat = 'depends_on = ["@g", "x0[2]"]\ninitial_depends_on = [["@g"], ["x0[1]"]]'
    grouped = spec.load_model(_with_knowns(tmp_path, 'g = ["u", { name = "k", kind = "constant" }]', flat))
    spelt = 'depends_on = ["u", { name = "k", kind = "constant" }, "x0[2]"]\n'
    spelt += 'initial_depends_on = [["u", { name = "k", kind = "constant" }], ["x0[1]"]]'
    (tmp_path / "spelt").mkdir()
    plain = spec.load_model(_write_model(tmp_path / "spelt", spelt))
    for key in ("depends_on", "initial_depends_on"):
        assert [getattr(s, key) for s in grouped.scalars] == [getattr(s, key) for s in plain.scalars]
    assert grouped.scalars[-1].depends_on  # the output's list is not empty


@pytest.mark.parametrize(
    "table, keys, message",
    [
        ('g = ["u"]', 'depends_on = ["@h"]', "'@h' names no list of the \\[knowns\\] table \\['g'\\]"),
        ('g = ["@f"]', 'depends_on = ["@g"]', "\\[knowns\\] g must be a list of variable names"),
        ('g = "u"', 'depends_on = ["@g"]', "\\[knowns\\] g must be a list of variable names"),
        ('g = ["nothing"]', 'depends_on = ["@g"]', "unknown variable 'nothing'"),
    ],
)
def test_a_bad_knowns_group_is_refused(tmp_path, table, keys, message):
    with pytest.raises(spec.SpecError, match=message) as err:
        spec.load_model(_with_knowns(tmp_path, table, keys))
    assert "variables.toml" in str(err.value)


def test_undeclared_dependencies_are_none_for_outputs_and_all_knowns_at_initialization(tmp_path):
    outputs, initial = _structure(tmp_path, "")
    assert outputs == [{"index": "6", "dependencies": ""}, {"index": "7", "dependencies": ""}]
    assert initial == [{"index": "6"}, {"index": "7"}]  # no attribute: FMI 2.0 reads it as every known


@pytest.mark.parametrize(
    "keys, message",
    [
        ('initial_depends_on = ["nothing"]', "unknown variable 'nothing'"),
        ('initial_depends_on = ["x0[3]"]', "unknown variable 'x0\\[3\\]'"),
        (
            'depends_on = ["y[2]"]',
            "y\\[2\\] has causality output; only input and parameter variables and continuous states and time",
        ),
        ('initial_depends_on = ["time"]', "unknown variable 'time'"),
        ('depends_on = ["time", "time"]', "time is listed twice"),
        ('initial_depends_on = ["y[1]"]', "y\\[1\\] has causality output"),
        ('initial_depends_on = [{ name = "u", kind = "fixed" }]', "kind 'fixed' of 'u' is not one of"),
        ('depends_on = [{ name = "n", kind = "constant" }]', "for Real variables only"),
        ('initial_depends_on = ["u", "u"]', "u is listed twice"),
        ('initial_depends_on = [["u"], ["u"], ["u"]]', "3 lists for the 2 elements"),
        ("initial_depends_on = [3]", "neither a variable name"),
    ],
)
def test_a_bad_dependency_is_refused_naming_file_variable_and_known(tmp_path, keys, message):
    with pytest.raises(spec.SpecError, match=message) as err:
        spec.load_model(_write_model(tmp_path, keys))
    assert "variables.toml" in str(err.value) and "(y)" in str(err.value)


def test_only_outputs_declare_dependencies(tmp_path):
    (tmp_path / "variables.toml").write_text(
        '[model]\nname = "T"\ndescription = "t"\n\n[[variable]]\nname = "u"\n'
        'causality = "input"\nunit = "1"\nstart = 0.0\ndescription = "d"\n'
        "depends_on = []\n"
    )
    with pytest.raises(spec.SpecError, match="only a variable of causality output declares it"):
        spec.load_model(tmp_path)


@pytest.mark.parametrize("model_dir", MODEL_DIRS, ids=lambda p: p.name)
def test_built_model_structure_is_the_declared_one(model_dir):
    """The FMU that was built carries the ModelStructure its variables.toml declares now."""
    model = spec.load_model(model_dir)
    md = read_model_description(built(model_dir))
    declared = {s.name: s for s in model.scalars}
    for u in md.outputs:
        want = fmi2.fmi2_depends_on(declared[u.variable.name], declared)
        assert sorted(d.name for d in u.dependencies) == sorted(n for n, _ in want), u.variable.name
    for u in md.initialUnknowns:
        want = declared[u.variable.name].initial_depends_on
        got = None if u.dependencies is None else sorted(d.name for d in u.dependencies)
        assert got == (None if want is None else sorted(n for n, _ in want)), u.variable.name


def _write_state_model(
    tmp_path: Path,
    interfaces: str = '["CoSimulation", "ModelExchange"]',
    derivative: str = 'unit = "m/s"\ndepends_on = ["u"]\ndescription = "rate"',
) -> Path:
    """x (a 2-element state output) driven by the input u: x' = u."""
    (tmp_path / "variables.toml").write_text(f"""[model]
name = "T"
description = "t"
interfaces = {interfaces}

[[variable]]
name = "u"
causality = "input"
unit = "m/s"
start = 0.0
description = "input"

[[variable]]
name = "x"
size = 2
causality = "output"
depends_on = [[{{ name = "x[1]", kind = "constant" }}], [{{ name = "x[2]", kind = "constant" }}]]
unit = "m"
description = "state"

[variable.derivative]
{derivative}
""")
    return tmp_path


def test_a_state_gets_a_derivative_variable_and_the_model_exchange_structure(tmp_path):
    """Indices: u 1, x 2-3, then der(x[1]) 4 and der(x[2]) 5 after every declared variable."""
    model = spec.load_model(_write_state_model(tmp_path))
    root = ET.fromstring(fmi2.model_description(model, "{guid}"))
    assert [e.tag for e in root if e.tag in ("ModelExchange", "CoSimulation")] == ["ModelExchange", "CoSimulation"]
    variables = root.find("ModelVariables").findall("ScalarVariable")
    assert [(v.get("name"), v.get("causality"), v.find("Real").get("derivative")) for v in variables[3:]] == [
        ("der(x[1])", "local", "2"),
        ("der(x[2])", "local", "3"),
    ]
    structure = {
        part: [u.attrib for u in root.find(f"ModelStructure/{part}")]
        for part in ("Outputs", "Derivatives", "InitialUnknowns")
    }
    assert structure["Outputs"] == [
        {"index": "2", "dependencies": "2", "dependenciesKind": "constant"},
        {"index": "3", "dependencies": "3", "dependenciesKind": "constant"},
    ]
    assert structure["Derivatives"] == [{"index": "4", "dependencies": "1"}, {"index": "5", "dependencies": "1"}]
    assert [u["index"] for u in structure["InitialUnknowns"]] == ["2", "3", "4", "5"]
    c_code.write_header(model, "{guid}", tmp_path)
    header = (tmp_path / "variables.h").read_text()
    assert "#define MODEL_EXCHANGE 1" in header and "#define NUM_STATES 2" in header
    assert "#define VR_der_x 3" in header


@pytest.mark.parametrize(
    "interfaces, derivative, message",
    [
        ('["CoSimulation"]', 'unit = "m/s"\ndescription = "rate"', "needs interfaces"),
        ('["CoSimulation", "Scheduled"]', 'unit = "m/s"\ndescription = "rate"', "must be distinct entries"),
        ('["ModelExchange"]', 'description = "rate"', "needs description and unit"),
        ('["ModelExchange"]', 'unit = "m/s"\ndescription = "rate"\ndepends_on = ["x"]\nnominal = 1.0', "unknown keys"),
        ('["ModelExchange"]', 'unit = "m/s"\ndescription = "rate"\ninitial_depends_on = ["x[1]"]', "causality output"),
    ],
)
def test_a_bad_state_declaration_is_refused(tmp_path, interfaces, derivative, message):
    with pytest.raises(spec.SpecError, match=message):
        spec.load_model(_write_state_model(tmp_path, interfaces, derivative))


def test_model_exchange_without_states_is_refused(tmp_path):
    (tmp_path / "variables.toml").write_text('[model]\nname = "T"\ndescription = "t"\ninterfaces = ["ModelExchange"]\n')
    with pytest.raises(spec.SpecError, match="declares its continuous states"):
        spec.load_model(tmp_path)


def test_a_partition_output_lists_its_clocks_inputs_and_declared_parameters():
    """The drive's Scheduled Execution tau: the clock and inputs of its partition (the current loop:
    the unclocked inputs it reads) and the parameters its equation reads (Kt, N, eta), by value
    reference."""
    model = spec.load_model(ROOT / "models_src" / "Motor8526Drive")
    root = ET.fromstring(fmi3.model_description(model, "{token}", scheduled=True))
    vr = {e.get("name"): e.get("valueReference") for e in root.find("ModelVariables")}
    clocks = {e.get("name"): e.get("valueReference") for e in root.find("ModelVariables").iter("Clock")}
    tau = next(u for u in root.iter("Output") if u.get("valueReference") == vr["tau"])
    partition = next(c for c in model.clocks if "tau" in c.variables)
    inputs = [v for v in partition.variables if next(s for s in model.scalars if s.base == v).causality == "input"]
    inputs += partition.reads
    assert inputs == ["tau_ff", "dq_meas"]
    want = {vr[n] for n in ["Kt", "N", "eta", *inputs]} | {clocks[partition.name]}
    assert tau.get("dependencies").split() == sorted(want, key=int)


def every_built_fmu() -> list[Path]:
    return sorted([*FMUS.glob("*.fmu"), *(FMUS / "fmi3").glob("*.fmu"), *(FMUS / "fmi3" / "scheduled").glob("*.fmu")])


def test_every_interface_element_carries_exactly_the_capability_tables_flags():
    """The XML's flags are capabilities.FLAGS for the build (version and interface): the table the
    C stubs and the refusal lines come from."""
    fmus = every_built_fmu()
    assert len(fmus) >= 3 * len(MODEL_DIRS) // 2, fmus
    for fmu in fmus:
        build, root = build_of_fmu(fmu), description_root(fmu)
        assert build.interfaces, fmu
        for tag in INTERFACE_TAGS:
            element = root.find(tag)
            if element is None:
                continue
            declared = {k: v for k, v in element.attrib.items() if k != "modelIdentifier"}
            assert declared == {k: fmi2.xml_value(v) for k, v in build.flags(tag).items()}, f"{fmu} <{tag}>"


def _with_indicator(tmp_path: Path, indicator: str, interfaces: str = '["CoSimulation", "ModelExchange"]') -> Path:
    """The state model with one more variable, z, declared by ``indicator``."""
    path = _write_state_model(tmp_path, interfaces) / "variables.toml"
    path.write_text(
        path.read_text().replace(
            '[[variable]]\nname = "x"',
            f'[[variable]]\nname = "z"\n{indicator}\ndescription = "indicator"\n\n[[variable]]\nname = "x"',
        )
    )
    return tmp_path


def test_an_event_indicator_is_counted_in_both_descriptions_and_the_c_tables(tmp_path):
    model = spec.load_model(_with_indicator(tmp_path, 'causality = "output"\nunit = "m"\nevent_indicator = true'))
    assert [s.name for s in model.event_indicators] == ["z"]
    assert ET.fromstring(fmi2.model_description(model, "{g}")).get("numberOfEventIndicators") == "1"
    structure = ET.fromstring(fmi3.model_description(model, "{g}")).find("ModelStructure")
    assert [e.attrib for e in structure.findall("EventIndicator")] == [{"valueReference": "2"}]  # u 1, z 2
    c_code.write_header(model, "{g}", tmp_path)
    c_code.write_table(model, tmp_path)
    assert "#define NUM_EVENT_INDICATORS 1" in (tmp_path / "variables.h").read_text()
    assert "EVENT_INDICATOR_VRS[] = {1u};" in (tmp_path / "variable_table.inc").read_text()


@pytest.mark.parametrize(
    "indicator, interfaces, message",
    [
        ('causality = "output"\nunit = "m"\nevent_indicator = true', '["CoSimulation"]', "needs interfaces"),
        ('causality = "output"\nunit = "m"\nevent_indicator = "yes"', None, "is not true or false"),
        ('causality = "output"\ntype = "Integer"\nevent_indicator = true', None, "scalar continuous Real"),
        (
            'causality = "parameter"\nvariability = "fixed"\nunit = "m"\nstart = 0.0\nevent_indicator = true',
            None,
            "output or local",
        ),
        ('causality = "output"\nunit = "m"\nsize = 2\nevent_indicator = true', None, "scalar continuous Real"),
    ],
)
def test_a_bad_event_indicator_is_refused_naming_file_and_variable(tmp_path, indicator, interfaces, message):
    if interfaces == '["CoSimulation"]':  # no Model Exchange: the state needs it first, so no state here
        (tmp_path / "variables.toml").write_text(
            f'[model]\nname = "T"\ndescription = "t"\n\n[[variable]]\nname = "z"\n{indicator}\ndescription = "d"\n'
        )
    else:
        _with_indicator(tmp_path, indicator)
    with pytest.raises(spec.SpecError, match=message) as refused:
        spec.load_model(tmp_path)
    assert "variables.toml" in str(refused.value)


# ---------------------------------------------------------------------- FMI 3.0's own types
GEAR_TYPE = (
    '[[type]]\nname = "Gear"\ndescription = "g"\nitems = [{ name = "p", value = 1 }, { name = "d", value = 4 }]\n'
)


def _fmi3_model(tmp_path: Path, variable: str, head: str = "fmi_versions = [3]\n", types: str = GEAR_TYPE) -> Path:
    (tmp_path / "variables.toml").write_text(
        f'[model]\nname = "T"\ndescription = "t"\n{head}\n{types}\n[[variable]]\n{variable}\n'
    )
    return tmp_path


INPUT = 'causality = "input"\ndescription = "d"\n'


@pytest.mark.parametrize(
    ("variable", "head", "message"),
    [
        (f'name = "x"\ntype = "Int8"\n{INPUT}start = 1', "", "fmi_versions = \\[3\\]"),
        (f'name = "x"\ntype = "Int8"\n{INPUT}start = 128', None, "128 is not a Int8 \\(-128 .. 127\\)"),
        (f'name = "x"\ntype = "UInt64"\n{INPUT}start = -1', None, "is not a UInt64"),
        (f'name = "x"\ntype = "Float32"\n{INPUT}unit = "1"\nstart = 1e39', None, "not a finite Float32"),
        (f'name = "x"\ntype = "Float32"\n{INPUT}start = 1.0', None, "unit"),
        (f'name = "x"\ntype = "Int16"\n{INPUT}variability = "continuous"\nstart = 1', None, "discrete at most"),
        (f'name = "x"\ntype = "Binary"\n{INPUT}start = "0g"', None, "hexadecimal"),
        (f'name = "x"\ntype = "Enumeration"\n{INPUT}start = "p"', None, "declared_type"),
        (f'name = "x"\ntype = "Enumeration"\ndeclared_type = "Nope"\n{INPUT}start = "p"', None, "Nope"),
        (f'name = "x"\ntype = "Enumeration"\ndeclared_type = "Gear"\n{INPUT}start = 2', None, "no item of"),
        (f'name = "x"\ntype = "Int8"\ndeclared_type = "Gear"\n{INPUT}start = 1', None, "declared_type"),
        (f'name = "x"\ntype = "Real"\nunit = "1"\ndimensions = [2, 0]\n{INPUT}start = 1.0', None, "positive"),
        (f'name = "x"\ntype = "Real"\nunit = "1"\nsize = 2\ndimensions = [2]\n{INPUT}start = 1.0', None, "both"),
        (f'name = "x"\ntype = "Complex"\n{INPUT}start = 1', None, "'Complex' is not one of"),
    ],
)
def test_a_bad_fmi3_type_declaration_is_refused_naming_what_is_wrong(tmp_path, variable, head, message):
    model_dir = _fmi3_model(tmp_path, variable, *(() if head is None else (head,)))
    with pytest.raises(spec.SpecError, match=message) as err:
        spec.load_model(model_dir)
    assert "variables.toml" in str(err.value) and ("(x)" in str(err.value) or "'x'" in str(err.value))


@pytest.mark.parametrize(
    "types",
    [
        '[[type]]\nname = "G"\ndescription = "g"\nitems = []\n',
        '[[type]]\nname = "G"\ndescription = "g"\nitems = [{ name = "a", value = 1 }, { name = "a", value = 2 }]\n',
        '[[type]]\nname = "G"\ndescription = "g"\nitems = [{ name = "a", value = 1 }, { name = "b", value = 1 }]\n',
        '[[type]]\nname = "G"\nitems = [{ name = "a", value = 1 }]\n',
        '[[type]]\nname = "G"\ndescription = "g"\nitems = [{ name = "a", value = 1.5 }]\n',
    ],
)
def test_a_bad_enumeration_type_is_refused(tmp_path, types):
    model_dir = _fmi3_model(tmp_path, f'name = "x"\ntype = "Int8"\n{INPUT}start = 1', types=types)
    with pytest.raises(spec.SpecError, match="type #1 \\(G\\)"):
        spec.load_model(model_dir)


def test_an_fmi3_only_model_has_no_fmi2_build_and_the_command_line_says_why(tmp_path):
    """fmugen refuses every FMI 2.0 command of an FMI 3.0-only model, naming the file and the
    versions it is built for; `versions` tells CMake which builds there are."""
    model_dir = _fmi3_model(tmp_path, f'name = "x"\ntype = "Int8"\n{INPUT}start = 1')
    with pytest.raises(spec.SpecError, match="built for FMI 3.0 only .* no FMI 2.0 build"):
        pack.generate(model_dir, tmp_path / "out", "")
    run = [sys.executable, "-m", "models_src.tools.fmugen"]
    for command in (["generate", str(model_dir), str(tmp_path / "out")], ["sources", str(model_dir)]):
        result = subprocess.run(run + command, cwd=ROOT, capture_output=True, text=True)
        assert result.returncode == 2 and "no FMI 2.0 build" in result.stderr and "Traceback" not in result.stderr
    versions = subprocess.run(run + ["versions", str(model_dir)], cwd=ROOT, capture_output=True, text=True)
    assert versions.stdout == "3"
    assert spec.load_model(ROOT / "models_src" / "MRobotArm").fmi_versions == (2, 3)
    # an array of more dimensions is FMI 2.0's scalars A[1,1], A[1,2], .. as well
    matrix = _fmi3_model(tmp_path, f'name = "A"\nunit = "1"\ndimensions = [2, 2]\n{INPUT}start = 1.0', head="")
    assert spec.load_model(matrix).fmi_versions == (2, 3)


def test_fmi3_types_are_written_as_the_standard_names_them(tmp_path):
    """Each type's element; a Float32 start rounded to single precision in the XML and the C table
    alike; 64-bit bounds exact in C; a Binary's start in hexadecimal; an Enumeration's declaredType
    and item value, its type under <TypeDefinitions>; a 2-D array's <Dimension>s, row-major names."""
    variables = [
        f'name = "f"\ntype = "Float32"\nunit = "1"\n{INPUT}start = 0.1',
        f'name = "i"\ntype = "Int64"\n{INPUT}start = -9223372036854775808\nmin = -9223372036854775808',
        f'name = "u"\ntype = "UInt64"\n{INPUT}start = 18446744073709551615',
        f'name = "b"\ntype = "Binary"\n{INPUT}start = "00ff"',
        f'name = "e"\ntype = "Enumeration"\ndeclared_type = "Gear"\n{INPUT}start = "d"',
        f'name = "A"\ntype = "Float64"\nunit = "1"\ndimensions = [2, 3]\n{INPUT}start = 1.0',
    ]
    model_dir = _fmi3_model(tmp_path, "\n[[variable]]\n".join(variables))
    model = spec.load_model(model_dir)
    assert [s.name for s in model.scalars if s.base == "A"] == [f"A[{i},{j}]" for i in (1, 2) for j in (1, 2, 3)]
    root = ET.fromstring(fmi3.model_description(model, "{token}"))
    by_name = {e.get("name"): e for e in root.find("ModelVariables")}
    single = float(np.float32(0.1))
    assert (by_name["f"].tag, float(by_name["f"].get("start"))) == ("Float32", single)
    assert (by_name["i"].tag, by_name["i"].get("start")) == ("Int64", "-9223372036854775808")
    assert by_name["u"].get("start") == "18446744073709551615"
    assert [s.get("value") for s in by_name["b"].iter("Start")] == ["00ff"]
    assert (by_name["e"].get("declaredType"), by_name["e"].get("start")) == ("Gear", "4")
    assert [d.get("start") for d in by_name["A"].iter("Dimension")] == ["2", "3"]
    [gear] = root.find("TypeDefinitions")
    assert [(i.get("name"), i.get("value")) for i in gear] == [("p", "1"), ("d", "4")]
    c_code.write_header(model, "{token}", tmp_path)
    c_code.write_table(model, tmp_path)
    table = (tmp_path / "variable_table.inc").read_text()
    assert f'{{"f", 0u, CAUSALITY_INPUT, VARIABILITY_CONTINUOUS, {single!r}, NULL' in table
    assert "{(-9223372036854775807LL - 1), (-9223372036854775807LL - 1), 0LL, NULL, 0u}, /* i */" in table
    assert "{18446744073709551615ULL, 0ULL, 0ULL}, /* u */" in table
    assert '"00ff"' in table and "ITEMS_Gear[] = {1LL, 4LL}" in table
    assert "#define FMU_FMI3_TYPES 1" in (tmp_path / "variables.h").read_text()


N = (
    'name = "n"\ntype = "UInt64"\ncausality = "structuralParameter"\nvariability = "fixed"\nstart = 3\nmax = 8\n'
    'description = "d"'
)
RAMP = 'name = "x"\nunit = "1"\ncausality = "output"\ndescription = "d"\n'


@pytest.mark.parametrize(
    ("variables", "message"),
    [
        ([N.replace('"UInt64"', '"Int32"')], "fixed or tunable UInt64"),
        ([N.replace("max = 8\n", "")], "declares its max"),
        ([N.replace('"fixed"', '"discrete"')], "fixed or tunable UInt64"),
        ([N, f'{RAMP}dimensions = ["m"]'], "names a structural parameter declared before"),
        ([N, f'{RAMP}dimensions = ["n", "n"]'], "at most one dimension"),
        ([f'{RAMP}dimensions = ["n"]', N], "declared before"),
        ([N, f'{RAMP.replace("output", "input")}dimensions = ["n"]\nstart = [1.0, 2.0, 3.0]'], "one start"),
    ],
)
def test_a_bad_structural_declaration_is_refused(tmp_path, variables, message):
    model_dir = _fmi3_model(tmp_path, "\n[[variable]]\n".join(variables), types="")
    with pytest.raises(spec.SpecError, match=message):
        spec.load_model(model_dir)


def test_an_array_sized_by_a_structural_parameter_has_room_for_its_max(tmp_path):
    """Storage for max elements (x[1] .. x[8] of n's max 8, times the other dimension), a <Dimension>
    naming n's value reference, FMI 3.0 only, and the Configuration Mode switched on in C."""
    model_dir = _fmi3_model(tmp_path, f'{N}\n\n[[variable]]\n{RAMP}dimensions = [2, "n"]', types="")
    model = spec.load_model(model_dir)
    assert len([s for s in model.scalars if s.base == "x"]) == 16 and model.structural_arrays == {"x": ("n", 2)}
    root = ET.fromstring(fmi3.model_description(model, "{token}"))
    by_name = {e.get("name"): e for e in root.find("ModelVariables")}
    assert [d.attrib for d in by_name["x"].iter("Dimension")] == [
        {"start": "2"},
        {"valueReference": by_name["n"].get("valueReference")},
    ]
    assert by_name["n"].get("causality") == "structuralParameter"
    c_code.write_header(model, "{token}", tmp_path)
    c_code.write_fmi3_table(model, tmp_path)
    assert "#define FMU_STRUCTURAL_PARAMETERS 1" in (tmp_path / "variables.h").read_text()
    assert f"{{{by_name['x'].get('valueReference')}u, VR_n, 2u}}" in (tmp_path / "fmi3_variable_table.inc").read_text()
    with pytest.raises(spec.SpecError, match="structural parameter"):
        spec.load_model(_fmi3_model(tmp_path, N, head="", types=""))
