"""Check cases for the vehicle parameters (``hyperftc.vehicle.parameters``).

=====================  ==================================================================
Case                   What it verifies
=====================  ==================================================================
paper data             the packaged TOML loads and carries the paper's Section 4 constants
                       and every Table 2 entry (transcribed here from the paper), with
                       the documented deviations only (h0 as printed, CD_0 as printed)
completeness           every dataclass field is in the TOML file and every TOML key is a
                       field; ``P`` indexes ``pack()`` in field order
immutability           parameters are frozen; ``replace``/``scaled``/``with_overrides``
                       return new objects and leave the original unchanged; the packed
                       array of a ``Vehicle`` is read-only
bad input              unknown names (override or file), missing names, NaN, inf,
                       strings, booleans and non-physical values raise ParameterError;
                       malformed TOML and a missing file raise ConfigError
round trip             a file written from ``as_dict()`` loads back to an equal object
=====================  ==================================================================
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from importlib import resources

import numpy as np
import pytest

from hyperftc.errors import ConfigError, HyperftcError, ParameterError
from hyperftc.vehicle import Vehicle, VehicleParameters
from hyperftc.vehicle.parameters import DERIVED, N_PARAMS, THRUST_FORM, THRUST_MODELS, P

# The paper, Section 4 (text) and Table 2, transcribed by hand: TOML name -> printed value.
PAPER_SECTION_4 = {
    "m": 147.9, "Iyy": 86722.54, "g": 32.17, "c_bar": 17.0, "S": 17.0, "z_T": 8.36,
    "rho0": 6.7429e-5, "h0": 80000.0, "hs": 21358.8,
    "zeta1": 0.02, "zeta2": 0.02, "zeta3": 0.02,
    "omega1": 21.17, "omega2": 53.92, "omega3": 109.1,
}
PAPER_TABLE_2 = {
    "CL_alpha": 5.9598, "CL_delta_e": 0.7341, "CL_0": -0.02438,
    "CL_eta1": -0.03410, "CL_eta2": -0.01737, "CL_eta3": -0.06758,
    "CD_alpha2": 7.9641, "CD_alpha": -0.07402, "CD_delta_e2": 0.9102, "CD_delta_e": 1.084e-6,
    "CD_0": -0.01988, "CD_eta1": 0.001293, "CD_eta2": 2.5523e-4, "CD_eta3": 0.002707,
    "CM_alpha2": 6.8888, "CM_alpha": 5.139, "CM_0": 0.1628, "CM_delta_e": -1.3642,
    "CM_eta1": 7.1776e-3, "CM_eta2": -0.03022, "CM_eta3": -0.01067,
    "CT_alpha3": 1.0929, "CT_alpha2": 0.9714, "CT_alpha": 0.03728, "CT_0": -0.02164,
    "CT_phi_alpha3": -14.038, "CT_phi_alpha2": -1.5839, "CT_phi_alpha": 0.6934,
    "CT_phi_0": 0.1990,
    "CT_eta1": 0.0027609, "CT_eta2": -0.0034979, "CT_eta3": -0.005331,
    "N1_alpha2": -0.08928, "N1_alpha": 0.3497, "N1_0": 2.7562e-3, "N1_delta_e": 0.03902,
    "N1_eta1": -9.3415e-4, "N1_eta2": -6.7015e-4, "N1_eta3": -1.8813e-3,
    "N2_alpha2": 8.8374e-2, "N2_alpha": 9.5685e-2, "N2_0": 1.3834e-3, "N2_delta_e": -2.4875e-2,
    "N2_eta1": 4.112e-4, "N2_eta2": 1.0924e-4, "N2_eta3": 8.5621e-4,
    "N3_alpha2": -7.4826e-2, "N3_alpha": 0.103, "N3_0": -1.9277e-3, "N3_delta_e": -4.2624e-3,
    "N3_eta1": 3.2963e-4, "N3_eta2": 3.0022e-4, "N3_eta3": 6.5423e-4,
}
# Not in the paper: our documented choices (docs/model.md).
OUR_CHOICES = {"phi_min", "phi_max", "delta_e_min_deg", "delta_e_max_deg",
               "h_min", "h_max", "V_min", "V_max"}


def _packaged_toml() -> dict:
    text = resources.files("hyperftc.data").joinpath("vehicle.toml").read_text()
    return tomllib.loads(text)


def _flat(doc: dict) -> dict:
    return {k: v for section in doc.values() for k, v in section.items()}


def _write_flat_toml(path, values: dict) -> None:
    path.write_text("".join(f"{k} = {v!r}\n" for k, v in values.items()))


@pytest.fixture(scope="module")
def params() -> VehicleParameters:
    return VehicleParameters.paper()


# --- the packaged data --------------------------------------------------------------------

def test_packaged_file_carries_the_papers_values(params):
    for name, value in {**PAPER_SECTION_4, **PAPER_TABLE_2}.items():
        assert getattr(params, name) == value, name


def test_every_parameter_is_either_the_papers_or_a_documented_choice():
    names = set(VehicleParameters.names())
    assert names == set(PAPER_SECTION_4) | set(PAPER_TABLE_2) | OUR_CHOICES
    assert not (set(PAPER_SECTION_4) | set(PAPER_TABLE_2)) & OUR_CHOICES


def test_actuator_defaults_are_the_documented_ones(params):
    assert params.phi_limits == (0.05, 1.5)
    lo, hi = params.delta_e_limits
    assert lo == pytest.approx(-math.pi / 9) and hi == pytest.approx(math.pi / 9)  # +/-20 deg


def test_every_field_is_in_the_toml_and_vice_versa():
    flat = _flat(_packaged_toml())
    assert set(flat) == set(VehicleParameters.names())
    assert len(flat) == len(VehicleParameters.names())  # no key in two sections


def test_sections_group_the_names_like_the_paper():
    doc = _packaged_toml()
    assert all(k.startswith("CL_") for k in doc["lift"])
    assert all(k.startswith("CD_") for k in doc["drag"])
    assert all(k.startswith("CM_") for k in doc["moment"])
    assert all(k.startswith("CT_") for k in doc["thrust"])
    assert all(k[0] == "N" and k[1] in "123" for k in doc["elastic"])


def test_P_indexes_pack_in_field_order(params):
    packed = params.pack()
    assert packed.dtype == np.float64 and packed.shape == (N_PARAMS,)
    names = list(VehicleParameters.names())
    assert [m.name for m in P] == names + list(DERIVED) + list(THRUST_FORM) + ["form"]
    for member in P:
        if member.name in THRUST_FORM:  # the thrust form's pair: qbar S scaling for the paper
            assert packed[member] == THRUST_MODELS[params.thrust_model][
                THRUST_FORM.index(member.name)]
            assert params.thrust_model == "dynamic_pressure"
        elif member.name == "form":  # the vehicle form the model terms dispatch on
            assert packed[member] == 0.0 and int(member) == N_PARAMS - 1
        elif member.name in DERIVED:  # the reciprocal of its base parameter
            assert packed[member] * getattr(params, DERIVED[member.name]) == pytest.approx(1.0,
                                                                                          rel=1e-15)
        else:
            assert packed[member] == getattr(params, member.name)
    assert len(set(int(m) for m in P)) == N_PARAMS == max(int(m) for m in P) + 1


def test_derived_entries_follow_overrides(params):
    heavy = params.replace(m=2.0 * params.m, hs=0.5 * params.hs)
    p = heavy.pack()
    assert p[P.inv_m] == 1.0 / heavy.m and p[P.inv_hs] == 1.0 / heavy.hs
    assert p[P.inv_Iyy] == 1.0 / params.Iyy


def test_vehicle_default_is_the_paper(params):
    assert Vehicle().params == params
    np.testing.assert_array_equal(Vehicle().packed, params.pack())


# --- immutability and overrides ---------------------------------------------------------

def test_parameters_are_frozen(params):
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.CD_0 = 0.010131
    assert params.CD_0 == -0.01988


def test_replace_returns_a_new_object_and_leaves_the_original(params):
    parker = params.replace(CD_0=0.010131, h0=85000.0)
    assert parker is not params
    assert parker.CD_0 == 0.010131 and parker.h0 == 85000.0
    assert params.CD_0 == -0.01988 and params.h0 == 80000.0
    changed = {n for n in params.names() if getattr(params, n) != getattr(parker, n)}
    assert changed == {"CD_0", "h0"}


def test_scaled_multiplies_only_the_named_parameters(params):
    s = params.scaled({"CM_delta_e": 0.5, "m": 2})
    assert s.CM_delta_e == pytest.approx(0.5 * params.CM_delta_e)
    assert s.m == pytest.approx(2 * params.m)
    assert s.CL_alpha == params.CL_alpha
    assert params.CM_delta_e == -1.3642


def test_vehicle_with_overrides_is_a_new_vehicle(vehicle):
    v2 = vehicle.with_overrides(CD_0=0.010131)
    assert v2 is not vehicle and v2 != vehicle
    assert vehicle.params.CD_0 == -0.01988
    assert v2.packed[P.CD_0] == 0.010131
    assert vehicle.packed[P.CD_0] == -0.01988


def test_vehicle_packed_array_is_read_only(vehicle):
    with pytest.raises(ValueError):
        vehicle.packed[P.CD_0] = 1.0
    assert vehicle.packed[P.CD_0] == -0.01988


# --- bad input -------------------------------------------------------------------------------

def test_unknown_override_name_raises(params, vehicle):
    with pytest.raises(ParameterError, match="CD_00"):
        params.replace(CD_00=1.0)
    with pytest.raises(ParameterError, match="nonsense"):
        params.scaled({"nonsense": 2.0})
    with pytest.raises(ParameterError):
        vehicle.with_overrides(UNKNOWN=1.0)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), "0.01", None, True])
def test_non_finite_or_non_number_values_raise(params, bad):
    with pytest.raises(ParameterError, match="CD_0"):
        params.replace(CD_0=bad)


@pytest.mark.parametrize("name, value", [("m", 0.0), ("Iyy", -1.0), ("rho0", 0.0), ("hs", -5.0),
                                         ("omega2", 0.0), ("zeta1", -0.01), ("phi_max", 0.01),
                                         ("delta_e_max_deg", -25.0), ("V_min", 0.0),
                                         ("h_max", 1000.0)])
def test_non_physical_values_raise(params, name, value):
    with pytest.raises(ParameterError):
        params.replace(**{name: value})


def test_errors_are_value_errors_of_the_package():
    assert issubclass(ParameterError, HyperftcError) and issubclass(ConfigError, HyperftcError)
    assert issubclass(HyperftcError, ValueError)


def test_unknown_name_in_toml_raises(tmp_path, params):
    values = params.as_dict() | {"CD_zero": 0.01}
    f = tmp_path / "v.toml"
    _write_flat_toml(f, values)
    with pytest.raises(ParameterError, match="CD_zero"):
        VehicleParameters.from_toml(f)


def test_missing_name_in_toml_raises(tmp_path, params):
    values = params.as_dict()
    del values["CM_delta_e"]
    f = tmp_path / "v.toml"
    _write_flat_toml(f, values)
    with pytest.raises(ParameterError, match="CM_delta_e"):
        VehicleParameters.from_toml(f)


def test_duplicate_name_across_sections_raises(tmp_path, params):
    values = params.as_dict()
    body = "".join(f"{k} = {v!r}\n" for k, v in values.items())
    f = tmp_path / "v.toml"
    f.write_text(body + "[other]\nCD_0 = 0.010131\n")
    with pytest.raises(ParameterError, match="CD_0"):
        VehicleParameters.from_toml(f)


@pytest.mark.parametrize("text", ['CD_0 = "abc"', "CD_0 = nan", "CD_0 = [1.0]"])
def test_bad_value_in_toml_raises(tmp_path, params, text):
    values = params.as_dict()
    del values["CD_0"]
    f = tmp_path / "v.toml"
    _write_flat_toml(f, values)
    f.write_text(f.read_text() + text + "\n")
    with pytest.raises(ParameterError, match="CD_0"):
        VehicleParameters.from_toml(f)


def test_malformed_toml_raises_config_error(tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text("[mass\nm = 147.9\n")
    with pytest.raises(ConfigError, match="malformed"):
        VehicleParameters.from_toml(f)
    with pytest.raises(ConfigError):
        Vehicle.from_toml(f)


def test_missing_file_raises_config_error(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        VehicleParameters.from_toml(tmp_path / "missing.toml")


def test_directory_instead_of_file_raises_config_error(tmp_path):
    with pytest.raises(ConfigError):
        VehicleParameters.from_toml(tmp_path)


# --- round trip ------------------------------------------------------------------------------

def test_from_toml_round_trips_as_dict(tmp_path, params):
    modified = params.replace(CD_0=0.010131, h0=85000.0, delta_e_max_deg=15.0)
    f = tmp_path / "parker.toml"
    _write_flat_toml(f, modified.as_dict())
    loaded = VehicleParameters.from_toml(f)
    assert loaded == modified and loaded != params
    assert Vehicle.from_toml(f) == Vehicle(modified)


def test_packaged_file_loads_through_from_toml(params):
    path = resources.files("hyperftc.data").joinpath("vehicle.toml")
    with resources.as_file(path) as p:
        assert VehicleParameters.from_toml(p) == params
