"""hdl.ports: the port list of a component, on a tiny stream component (``inspected_add_one``)."""

import pytest

from robocordic.hdl.ports import port_members, ports_of


def test_ports_skip_const_members(inspected_add_one):
    dut = inspected_add_one
    ports = ports_of(dut)
    names = [p.name for p in ports]
    # i: payload, valid, ready; o: same; flag: payload, valid (its ready is Const 1); count.
    assert sorted(names) == sorted(["i__payload", "i__valid", "i__ready", "o__payload", "o__valid",
                                    "o__ready", "flag__payload", "flag__valid", "count"])
    with pytest.raises(TypeError, match="no wiring.Signature"):
        ports_of(object())


def test_port_members_names_and_directions(inspected_add_one):
    members = {name: is_input for name, _value, is_input in port_members(inspected_add_one)}
    assert members["i__payload"] and members["i__valid"] and not members["i__ready"]
    assert not members["o__payload"] and members["o__ready"] and not members["count"]
    assert [v for _n, v, _d in port_members(inspected_add_one)] == ports_of(inspected_add_one)
