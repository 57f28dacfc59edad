"""experiments.slim_wheels: the device's wheels without what no GPU job uses."""

from __future__ import annotations

import zipfile
from pathlib import Path

from experiments import slim_wheels


def _wheel(path: Path, files: dict[str, bytes]) -> Path:
    record = "".join(f"{name},sha256=x,{len(data)}\n" for name, data in files.items())
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in files.items():
            z.writestr(name, data)
        z.writestr(path.name.split("-")[0] + "-1.0.dist-info/RECORD", record)
    return path


def test_slims_mjx_removes_studio_keeps_the_rest(tmp_path, capsys):
    big = bytes(range(256)) * 400
    mjx = _wheel(
        tmp_path / "mujoco_mjx-3.17.0-py3-none-any.whl",
        {
            "mujoco/mjx/__init__.py": b"x = 1\n",
            "mujoco/mjx/_src/forward.py": b"y = 2\n",
            "mujoco/mjx/test_data/humanoid/humanoid.xml": big,
            "mujoco/mjx/test_data/meshes/a.stl": big,
        },
    )
    _wheel(tmp_path / "mujoco_studio-4.0.1-cp312-none-any.whl", {"s/a.so": big})
    brax = _wheel(tmp_path / "brax-0.14.2-py3-none-any.whl", {"brax/a.py": b"z\n"})
    gl = _wheel(tmp_path / "pyopengl-3.1.10-py3-none-any.whl", {"OpenGL/a.py": b"g\n"})
    brax_bytes, before = brax.read_bytes(), mjx.stat().st_size

    assert slim_wheels.main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "removed mujoco_studio-4.0.1" in out
    assert "without mujoco/mjx/test_data/" in out
    assert not (tmp_path / "mujoco_studio-4.0.1-cp312-none-any.whl").exists()
    assert gl.exists() and brax.read_bytes() == brax_bytes  # untouched
    assert mjx.stat().st_size < before
    with zipfile.ZipFile(mjx) as z:
        names = z.namelist()
        assert {"mujoco/mjx/__init__.py", "mujoco/mjx/_src/forward.py"} <= set(names)
        assert not [n for n in names if "/test_data/" in n]
        assert z.read("mujoco/mjx/_src/forward.py") == b"y = 2\n"
        record = z.read("mujoco_mjx-1.0.dist-info/RECORD").decode()
        assert "test_data" not in record and "mujoco/mjx/__init__.py," in record
    # a second run changes nothing; --drop-render then removes PyOpenGL
    assert slim_wheels.main([str(tmp_path)]) == 0
    assert "nothing to slim" in capsys.readouterr().out
    assert slim_wheels.main([str(tmp_path), "--drop-render"]) == 0
    assert not gl.exists()


def test_no_wheels_is_exit_2_naming_the_way_out(tmp_path, capsys):
    assert slim_wheels.main([str(tmp_path / "nope")]) == 2
    assert "device-wheels.sh" in capsys.readouterr().err
    assert slim_wheels.main([str(tmp_path)]) == 2  # a folder without wheels
