"""One schema check for every stored format (humi.schema): another format, an older and a
newer version each get one line that says what the file is and what to do."""

import json
import shutil

import pytest

from humi.errors import InputError
from humi.schema import SchemaError, check_schema, parse_schema
from tests.conftest import REPO, run_main


def test_the_check_names_the_way_forward():
    check_schema("humi.session/1", "humi.session/1", "s.json", "a session", "record one")
    with pytest.raises(SchemaError, match=r"s.json: not a session \(schema 'x'.*record one"):
        check_schema("x", "humi.session/1", "s.json", "a session", "record one")
    with pytest.raises(SchemaError, match="not a session"):
        check_schema("humi.telemetry/1", "humi.session/1", "s.json", "a session", "record one")
    with pytest.raises(SchemaError, match=r"a session of an older humi \(schema humi.session/1; "
                                          r"this humi reads humi.session/2\); record one"):
        check_schema("humi.session/1", "humi.session/2", "s.json", "a session", "record one")
    with pytest.raises(SchemaError, match=r"of a newer humi.*upgrade humi") as caught:
        check_schema("humi.session/3", "humi.session/2", "s.json", "a session", "record one")
    assert isinstance(caught.value, InputError) and caught.value.found == "humi.session/3"
    assert parse_schema("humi.dataset/3") == ("humi.dataset", 3)
    assert parse_schema("humi.dataset/x") is None and parse_schema(None) is None


def test_a_session_of_another_version_is_one_line(tmp_path):
    """A reader through the CLI: ``humi session info`` on a session whose description says
    a newer version; nothing is changed."""
    session = tmp_path / "session"
    shutil.copytree(REPO / "data" / "sample" / "session", session)
    meta = json.loads((session / "session.json").read_text())
    meta["schema"] = "humi.session/9"
    (session / "session.json").write_text(json.dumps(meta))
    before = (session / "session.json").read_bytes()
    code, _, err = run_main("session", "info", str(session))
    assert code == 2 and err.count("\n") == 1
    assert "a humi session description of a newer humi (schema humi.session/9" in err
    assert "upgrade humi" in err and (session / "session.json").read_bytes() == before
