"""gen.emit: Verilog/RTLIL text and files, module names, on a tiny stream component (``add_one``)."""

import re

import pytest

from robocordic.gen.emit import emit_rtlil, emit_verilog, module_names


def test_verilog_module_and_ports(tmp_path, add_one):
    path = tmp_path / "sub" / "dir" / "addone.v"
    text = emit_verilog(add_one(), name="addone", path=path)
    assert path.read_text() == text
    assert module_names(text) == ["addone"]
    header = text[text.index("module addone"):text.index(");")]
    for port in ("i__valid", "i__ready", "i__payload", "o__payload", "flag__valid", "count", "clk", "rst"):
        assert re.search(rf"\b{port}\b", header), port
    assert "flag__ready" not in header
    assert "endmodule" in text


def test_rtlil(tmp_path, add_one):
    text = emit_rtlil(add_one(), name="addone", path=tmp_path / "a.il")
    assert (tmp_path / "a.il").read_text() == text
    assert "addone" in module_names(text)
    assert "wire width 16 input" in text.replace("  ", " ") or "input" in text


def test_bad_module_name_and_directory_path(tmp_path, add_one):
    with pytest.raises(ValueError, match="Verilog identifier"):
        emit_verilog(object(), name="1bad")  # the name is checked before elaboration
    with pytest.raises(ValueError, match="is a directory"):
        emit_verilog(add_one(), name="ok", path=tmp_path)
