import importlib.util
import json
import sys
from pathlib import Path

import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING

DEVICES = ["cpu"] + [str(d) for d in wp.get_cuda_devices()]


@pytest.fixture(params=DEVICES)
def device(request):
    """Each test taking ``device`` runs once per Warp device: cpu, plus every CUDA device."""
    return request.param


@pytest.fixture
def devices():
    return list(DEVICES)


@pytest.fixture
def copy_robot(tmp_path):
    """copy_robot(urdf, description=None, edit=None, description_edit=None): a copy of a robot's URDF (and its
    description) in tmp_path, the URDF text passed through edit(text) and the description's dict through
    description_edit(dict); returns the copied URDF's path."""

    def copy(urdf: Path, description: Path | None = None, edit=None, description_edit=None) -> Path:
        text = urdf.read_text()
        if edit is not None:
            edited = edit(text)
            assert edited != text, "the test's edit did not apply"
            text = edited
        (tmp_path / urdf.name).write_text(text)
        if description is not None:
            desc = json.loads(description.read_text())
            if description_edit is not None:
                description_edit(desc)
            (tmp_path / description.name).write_text(json.dumps(desc))
        return tmp_path / urdf.name

    return copy


@pytest.fixture(scope="session")
def generator():
    """robots/generate_hexapod.py as a module: the packaged robot files' source of truth."""
    path = Path(__file__).resolve().parent.parent / "robots" / "generate_hexapod.py"
    spec = importlib.util.spec_from_file_location("generate_hexapod", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module
