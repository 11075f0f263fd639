"""Units on every connection (cosim/model/units.py): converted exactly where the ends are of one
dimension, refused at load where they are not, unitless ends noted, the system file's explicit
choices honoured, and both engines giving the same bits.

The FMU: TestUnits (models_src/TestUnits), FMI 2.0 and 3.0. Instance ``src`` publishes
angle [deg] = 30 + 90 t, length [mm] = 250 + 100 t, temperature [degC] = 20 + 5 t and
torque [N.m] = 1.5 + 0.5 t; instance ``dst`` takes them in rad, m, K and N.m and reports in each
*_used output the input its last step was taken with. Under Jacobi the step ending at t_k was
given src's outputs at t_(k-1) (at t_0 for the first row, from initialization), so the recorded
dst.*_used[k] is the conversion of src's recorded output at row max(k - 1, 0).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.api import master_for
from cosim.fmi.description import Unit
from cosim.model.system import SystemFileError, load_system
from cosim.model.units import CONVERTED, MISMATCH, SAME, UNITLESS, UnitCheck, check_units
from helpers import FMUS, fmu_path, require_built
from helpers.fmus import edited_fmu

STEP, STOP = 1e-3, 0.05
DEG = math.pi / 180.0
QUANTITIES = ("angle", "length", "temperature", "torque")
# (factor, offset) of each quantity's conversion from src's unit into dst's
CONVERSIONS = {"angle": (DEG, 0.0), "length": (1e-3, 0.0), "temperature": (1.0, 273.15), "torque": (1.0, 0.0)}
# each output as a function of time, in its own unit (the model's equations)
LINES = {"angle": (30.0, 90.0), "length": (250.0, 100.0), "temperature": (20.0, 5.0), "torque": (1.5, 0.5)}


def _fmu(fmi: str) -> str:
    path = FMUS / "fmi3" / "TestUnits.fmu" if fmi == "fmi3" else fmu_path("TestUnits")
    require_built(path)
    return str(path)


def _system(tmp_path, connections: str, fmi: str = "fmi2", extrapolation: str = "zoh", src_fmu: str | None = None):
    """src and dst (TestUnits) with ``connections`` (TOML text), every output recorded."""
    body = f"""
name = "units"
stop_time = {STOP!r}
base_tick = {STEP!r}
algorithm = "jacobi"
extrapolation = "{extrapolation}"

[[instance]]
name = "src"
fmu = "{src_fmu or _fmu(fmi)}"
step = {STEP!r}

[[instance]]
name = "dst"
fmu = "{_fmu(fmi)}"
step = {STEP!r}
{connections}
"""
    path = tmp_path / f"units_{fmi}.toml"
    path.write_text(body)
    return path


def _connection(src: str, dst: str, extra: str = "") -> str:
    return f'\n[[connection]]\nfrom = "{src}"\nto = "{dst}"\n{extra}\n'


EVERY_QUANTITY = "".join(_connection(f"src.{q}", f"dst.{q}_in") for q in QUANTITIES)


def _run(path, engine: str, coupling_estimate: bool | None = None):
    result = master_for(load_system(path), engine=engine, coupling_estimate=coupling_estimate).run()
    assert result.status == "complete", result.error
    return result


def _previous_row(column: np.ndarray) -> np.ndarray:
    """The value each row's step was given under Jacobi: the row before (the first row's own)."""
    return np.concatenate([column[:1], column[:-1]])


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_degrees_millimetres_celsius_converted_exactly(tmp_path, fmi):
    """deg into rad, mm into m, degC into K: each input given a * x + b with a and b from the unit
    definitions (pi/180, 1e-3; 1 and 273.15), the same bits as numpy's x * a + b and the analytic
    value to rounding; N.m into N.m passed as it is. Both engines: the same bits."""
    path = _system(tmp_path, EVERY_QUANTITY, fmi)
    system = load_system(path)
    converted = {c.dst_var: (c.factor, c.offset) for c in system.connections if c.converts}
    assert converted == {f"{q}_in": CONVERSIONS[q] for q in ("angle", "length", "temperature")}
    python, native = _run(path, "python"), _run(path, "native")
    assert python.table.keys() == native.table.keys()
    for column in python.table:
        assert python[column].tobytes() == native[column].tobytes(), column
    t_given = _previous_row(python.time)
    for q in QUANTITIES:
        a, b = CONVERSIONS[q]
        given = _previous_row(python[f"src.{q}"])
        used = python[f"dst.{q}_used"]
        assert used.tobytes() == (given * a + (b or -0.0)).tobytes(), q
        c0, c1 = LINES[q]
        np.testing.assert_allclose(used, (c0 + c1 * t_given) * a + b, rtol=4e-16, atol=0, err_msg=q)
    units = python.summary["units"]
    assert units["checked"] == 4
    assert [(n["connection"], n["factor"], n["offset"]) for n in units["converted"]] == [
        (f"src.{q} -> dst.{q}_in", *CONVERSIONS[q]) for q in ("angle", "length", "temperature")
    ]
    assert units["converted"][0]["from_unit"] == "deg (rad)" and units["converted"][0]["to_unit"] == "rad"
    assert units["unitless"] == units["ignored"] == units["explicit"] == []


@pytest.mark.parametrize("extrapolation", ["linear", "quadratic"])
def test_conversion_after_extrapolation_both_engines_equal(tmp_path, extrapolation):
    """With extrapolation and the coupling estimate the input is converted after it is
    extrapolated, in either engine the same bits; the extrapolated angle of a line in time is the
    line, so the converted value still matches its conversion of the line to rounding."""
    path = _system(tmp_path, EVERY_QUANTITY, "fmi3", extrapolation)
    python, native = _run(path, "python", True), _run(path, "native", True)
    for column in python.table:
        assert python[column].tobytes() == native[column].tobytes(), column
    assert python.summary["coupling"] == {**native.summary["coupling"], "engine": "python"}
    t = python.time
    c0, c1 = LINES["angle"]
    # from the third row on the extrapolation reaches the step's own interval (the mean over it)
    np.testing.assert_allclose(python["dst.angle_used"][3:], (c0 + c1 * (t[3:] - STEP / 2)) * DEG, rtol=1e-12)


def test_different_dimensions_refused_naming_both_ends_and_units(tmp_path):
    """rad into N.m (and deg into N.m, N.m into K) refused when the system is loaded, each in the
    one-pass list with the file, the connection and both units; an unknown field beside them is
    listed too."""
    connections = (
        _connection("dst.angle_used", "src.torque_in")
        + _connection("src.angle", "dst.torque_in")
        + _connection("src.torque", "dst.temperature_in")
        + _connection("src.length", "dst.length_in")
    )
    path = _system(tmp_path, connections)
    path.write_text("stop_tim = 1.0\n" + path.read_text())
    with pytest.raises(SystemFileError) as err:
        load_system(path)
    problems = err.value.problems
    assert len(problems) == 4, problems
    assert any("field 'stop_tim': unknown field" in p for p in problems)
    assert any(
        p.startswith(
            f"{path.name}: connection[0]: units: dst.angle_used is in rad but src.torque_in is in N.m "
            "(kg.m2.s-2): different dimensions"
        )
        for p in problems
    )
    assert any("connection[1]: units: src.angle is in deg (rad) but dst.torque_in is in N.m" in p for p in problems)
    assert any(
        "connection[2]: units: src.torque is in N.m (kg.m2.s-2) but dst.temperature_in is in K" in p for p in problems
    )
    assert not any("connection[3]" in p for p in problems)


def test_rad_into_rad_per_second_refused_in_the_mrobot_fmus(tmp_path):
    """The issue's case: pendulum.q (rad) into drive.dq_meas (rad/s) is refused, naming both."""
    path = tmp_path / "wrong.toml"
    path.write_text(
        f"""
name = "wrong"
stop_time = 0.01
base_tick = 1e-3

[[instance]]
name = "pendulum"
fmu = "{fmu_path("Pendulum")}"
step = 1e-3

[[instance]]
name = "drive"
fmu = "{fmu_path("Motor8526Drive")}"
step = 1e-3
{_connection("pendulum.q", "drive.dq_meas")}
"""
    )
    with pytest.raises(SystemFileError) as err:
        load_system(path)
    (problem,) = err.value.problems
    assert "connection[0]: units: pendulum.q is in rad but drive.dq_meas is in rad/s (s-1.rad)" in problem
    assert "different dimensions" in problem


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_unitless_end_allowed_with_a_note(tmp_path, fmi):
    """An output without a unit (TestUnits with angle's unit taken out of its modelDescription.xml)
    drives the rad input as it is, and the summary names the connection."""
    pattern = r'(<Real) unit="deg"' if fmi == "fmi2" else r'(<Float64 name="angle" [^>]*) unit="deg"'
    unitless = edited_fmu(_fmu(fmi), tmp_path / "Unitless.fmu", [(pattern, r"\1")])
    path = _system(tmp_path, _connection("src.angle", "dst.angle_in"), fmi, src_fmu=unitless)
    result = _run(path, "native")
    assert result["dst.angle_used"].tobytes() == _previous_row(result["src.angle"]).tobytes()
    assert result.summary["units"]["unitless"] == [
        {"connection": "src.angle -> dst.angle_in", "from_unit": "no unit", "to_unit": "rad"}
    ]


def test_explicit_ignore_and_factor(tmp_path):
    """units = "ignore" passes rad into N.m as it is; factor and offset convert as given, whatever
    the units (here deg into rad by 2 x + 1 instead of pi/180); each named in the summary."""
    connections = _connection("src.angle", "dst.angle_in", "factor = 2.0\noffset = 1.0") + _connection(
        "src.length", "dst.torque_in", 'units = "ignore"'
    )
    path = _system(tmp_path, connections)
    python, native = _run(path, "python"), _run(path, "native")
    for column in python.table:
        assert python[column].tobytes() == native[column].tobytes(), column
    assert python["dst.angle_used"].tobytes() == (_previous_row(python["src.angle"]) * 2.0 + 1.0).tobytes()
    assert python["dst.torque_used"].tobytes() == _previous_row(python["src.length"]).tobytes()
    units = python.summary["units"]
    assert units["explicit"] == [
        {
            "connection": "src.angle -> dst.angle_in",
            "from_unit": "deg (rad)",
            "to_unit": "rad",
            "factor": 2.0,
            "offset": 1.0,
        }
    ]
    assert units["ignored"] == [
        {"connection": "src.length -> dst.torque_in", "from_unit": "mm (m)", "to_unit": "N.m (kg.m2.s-2)"}
    ]


def test_bad_unit_fields_and_integer_conversion_refused(tmp_path):
    """Every wrong unit field named in one pass: an unknown choice, a factor that is no number, a
    zero factor, ignore beside a factor, an unknown field, and a factor on an Integer connection
    (only Real and Float32 values are converted)."""
    counter = fmu_path("TestCounter")
    connections = (
        _connection("src.angle", "dst.angle_in", 'units = "maybe"')
        + _connection("src.length", "dst.length_in", 'factor = "x"')
        + _connection("src.temperature", "dst.temperature_in", "factor = 0")
        + _connection("src.torque", "dst.torque_in", 'units = "ignore"\nfactor = 2.0')
        + _connection("src.torque", "dst.torque_in", "gain = 2.0")
        + f'\n[[instance]]\nname = "c1"\nfmu = "{counter}"\nstep = {STEP!r}\n'
        + f'\n[[instance]]\nname = "c2"\nfmu = "{counter}"\nstep = {STEP!r}\n'
        + _connection("c1.k_out", "c2.k_in", "factor = 2.0")
    )
    with pytest.raises(SystemFileError) as err:
        load_system(_system(tmp_path, connections))
    text = str(err.value)
    assert "connection[0] field 'units': 'maybe' is not one of 'check', 'ignore'" in text
    assert "connection[1] field 'factor': 'x' is not a finite number" in text
    assert "connection[2] field 'factor': 0 would give the input 0" in text
    assert "connection[3] field 'units': 'ignore' passes the value as it is" in text
    assert "connection[4] field 'gain': unknown field" in text
    assert (
        "connection[5]: factor/offset: c1.k_out -> c2.k_in connects Integer to Integer: only Real and Float32" in text
    )
    assert len(err.value.problems) == 6, err.value.problems


def _unit(name, exponents=None, factor=1.0, offset=0.0, relative=False):
    return Unit(name, exponents, factor, offset, relative=relative)


RAD = (0, 0, 0, 0, 0, 0, 0, 1)
KELVIN = (0, 0, 0, 0, 1, 0, 0, 0)


def test_unit_decisions():
    """check_units on the cases the module's table lists, from units as a model description gives
    them: degC into degF and back exactly inverse up to rounding, a relative quantity without the
    offsets, a unit without a <BaseUnit> compared by its name (an SI symbol stands for itself)."""
    deg = _unit("deg", RAD, DEG)
    assert check_units(deg, _unit("rad", RAD)) == UnitCheck(CONVERTED, DEG, 0.0)
    assert check_units(_unit("rad", RAD), deg).factor == 1.0 / DEG
    celsius, fahrenheit = _unit("degC", KELVIN, 1.0, 273.15), _unit("degF", KELVIN, 5.0 / 9.0, 255.3722222222222)
    to_f = check_units(celsius, fahrenheit)
    assert to_f.kind == CONVERTED and 100.0 * to_f.factor + to_f.offset == pytest.approx(212.0, abs=1e-12)
    assert check_units(_unit("degC", KELVIN, 1.0, 273.15, relative=True), _unit("K", KELVIN)).kind == SAME
    assert check_units(_unit("m"), _unit("m")).kind == SAME  # no <BaseUnit>: the same name
    assert check_units(_unit("m", (0, 1, 0, 0, 0, 0, 0, 0)), _unit("mm", (0, 1, 0, 0, 0, 0, 0, 0), 1e-3)).factor == 1e3
    assert check_units(_unit("furlong"), _unit("m", (0, 1, 0, 0, 0, 0, 0, 0))).kind == MISMATCH
    assert check_units(None, _unit("rad", RAD)).kind == UNITLESS


def test_every_mrobot_system_loads_with_its_units_as_they_were(tmp_path):
    """The MRobot systems convert nothing; loops' two TestSignal steps into a torque and a velocity
    input (a reference declared in rad) are the only mismatches, accepted in its file."""
    from cosim.model.system import load_named_system

    for name in ("draw_m", "energy", "pendulum", "loops"):
        system = load_named_system(name)
        assert not any(c.converts for c in system.connections), name
        kinds = {(n.kind, n.connection) for n in system.unit_notes}
        expected = (
            {("ignored", "ref_i.y -> drive_i.tau_ff"), ("ignored", "ref_v.y -> drive_v.dq_ref")}
            if name == "loops"
            else set()
        )
        assert kinds == expected, name


def test_float32_inputs_converted_in_double_and_rounded_once(tmp_path):
    """Float32 values (TestTypes, FMI 3.0): a factor and offset on a Float32 -> Float32 connection
    computed in double and rounded once into the Float32 input, and on a Float32 -> Float64 one
    (widened at the GET) in double; both engines the same bits. b's y_Float32 drives a back (times
    4), so the values move from step to step."""
    path = FMUS / "fmi3" / "TestTypes.fmu"
    require_built(path)
    factor, offset = 0.1, 1.0 / 3.0
    connections = (
        _connection("a.y_Float32", "b.u_Float32", f"factor = {factor!r}\noffset = {offset!r}")
        + _connection("a.y_Float32", "b.u_Float64", f"factor = {factor!r}")
        + _connection("b.y_Float32", "a.u_Float32", "factor = 4.0")
    )
    system = tmp_path / "float32.toml"
    system.write_text(
        f"""
name = "float32"
stop_time = 0.01
base_tick = 1e-3
algorithm = "jacobi"

[[instance]]
name = "a"
fmu = "{path}"
step = 1e-3
parameters = {{ k_Float32 = 1.25 }}

[[instance]]
name = "b"
fmu = "{path}"
step = 1e-3
{connections}

[record]
variables = ["a.y_Float32", "b.u_Float32", "b.u_Float64"]
"""
    )
    python, native = _run(system, "python"), _run(system, "native")
    for column in python.table:
        assert python[column].tobytes() == native[column].tobytes(), column
    given = _previous_row(python["a.y_Float32"]).astype(np.float64)
    assert python["b.u_Float32"].dtype == np.float32
    assert python["b.u_Float32"].tobytes() == (given * factor + offset).astype(np.float32).tobytes()
    assert python["b.u_Float64"].tobytes() == (given * factor + -0.0).tobytes()


DEG_DEFINITION = r'<Unit name="deg">\s*<BaseUnit rad="1" factor="0.017453292519943295" />\s*</Unit>'
# edits of src's FMI 2.0 modelDescription.xml, and what then becomes of src.angle -> dst.angle_in
DESCRIPTIONS = {
    # the unit through a declared type: converted as before
    "declared type": (
        [
            (r'<Real unit="deg" />', '<Real declaredType="Angle" />'),
            (
                r"</UnitDefinitions>",
                '</UnitDefinitions>\n  <TypeDefinitions>\n    <SimpleType name="Angle">\n'
                '      <Real unit="deg" />\n    </SimpleType>\n  </TypeDefinitions>',
            ),
        ],
        None,
    ),
    # a unit without <BaseUnit>: nothing relates deg to rad
    "no BaseUnit": ([(DEG_DEFINITION, '<Unit name="deg" />')], "the model description gives 'deg' no <BaseUnit>"),
    # the output's unit an SI symbol without <BaseUnit> (rad): taken as itself, the input's unit
    "renamed": ([(DEG_DEFINITION, '<Unit name="rad" />'), (r'<Real unit="deg" />', '<Real unit="rad" />')], None),
}


@pytest.mark.parametrize("case", DESCRIPTIONS)
def test_units_as_model_descriptions_write_them(tmp_path, case):
    """A unit given through a declared type is converted; a unit without <BaseUnit> into another
    name is refused, naming it; an SI symbol without <BaseUnit> ("rad") stands for itself."""
    edits, refusal = DESCRIPTIONS[case]
    src = edited_fmu(_fmu("fmi2"), tmp_path / "Edited.fmu", edits)
    path = _system(tmp_path, _connection("src.angle", "dst.angle_in"), src_fmu=src)
    if refusal is not None:
        with pytest.raises(SystemFileError, match=refusal):
            load_system(path)
        return
    (connection,) = load_system(path).connections
    assert (connection.factor, connection.offset) == ((DEG, 0.0) if case == "declared type" else (1.0, 0.0))
