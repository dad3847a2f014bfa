"""The error tree: every kind a HumiError (the CLI's one line), each raised where it says."""

from pathlib import Path

import pytest

from humi.errors import (
    ConfigError,
    HumiError,
    InputError,
    MissingDependencyError,
    OutputError,
    UnknownNameError,
)


def test_every_kind_is_a_humi_error():
    from humi.deploy.protocol import ProtocolError

    for kind in (InputError, OutputError, ConfigError, UnknownNameError,
                 MissingDependencyError, ProtocolError):
        assert issubclass(kind, HumiError)
    assert issubclass(ProtocolError, InputError) and issubclass(UnknownNameError, ConfigError)


def test_an_unknown_name_lists_the_valid_ones():
    from humi.process.gripper_layout import PRESETS, preset

    with pytest.raises(UnknownNameError) as caught:
        preset("left-handed")
    assert caught.value.name == "left-handed" and set(caught.value.valid) == set(PRESETS)
    assert "unknown gripper layout 'left-handed'; use one of" in str(caught.value)


def test_inputs_and_outputs_raise_their_kind(tmp_path):
    from humi.capture.session import Session
    from humi.cli.outputs import output_file
    from humi.datasets import HighLevelDataset, Motion

    with pytest.raises(InputError, match="not a humi session"):
        Session.open(tmp_path)
    with pytest.raises(InputError, match="no such dataset"):
        HighLevelDataset(tmp_path / "none.zarr")
    with pytest.raises(InputError, match="no such file"):
        Motion.load(tmp_path / "none.npz")
    existing = tmp_path / "a.txt"
    existing.write_text("kept")
    with pytest.raises(OutputError, match="--force"):
        output_file(existing)
    with pytest.raises(OutputError, match="is the input"):
        output_file(Path(existing), existing, force=True)
