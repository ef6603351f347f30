"""Each zip file extracted and read once per process (cosim.files), never served for a changed file.

Through fmpy with the built TrackModule: two FmuFiles of one file share the
extraction and the model description, and the instances of both run; an
instance after the first gives its FMI functions the signatures fmpy's own
instance class reads for itself (cosim.host reads them once per class).  With
small zip files: a file rewritten with other content of the same size and
modification time is extracted and read afresh; the extractions nobody holds
beyond ``KEPT`` are removed, a held one never; the process's folder is
removed when the process exits, and a forked child's exit leaves its
parent's alone; a member path with a backslash, a drive, a leading slash
(as fmpy refuses them) or a ``..`` is refused; of ``binaries/`` only this platform's
folders are extracted.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest
from fmpy.fmi2 import FMU2Model, FMU2Slave

from cosim import files
from cosim.host import FmuFile


def write_zip(path: Path, text: str) -> Path:
    with zipfile.ZipFile(path, "w") as package:
        package.writestr("content.txt", text)
    return path


def content(path: str) -> str:
    return Path(path, "content.txt").read_text()


def read_content(path: str) -> str:
    with zipfile.ZipFile(path) as package:
        return package.read("content.txt").decode()


def test_two_fmu_files_of_one_fmu_share_its_extraction_and_both_run(built_fmus):
    path = built_fmus["TrackModule"]
    with FmuFile(path) as first, FmuFile(path) as second:
        assert first.unzip_dir == second.unzip_dir
        assert first.model_description is second.model_description
        outputs = []
        for fmu in (first, second):
            track = fmu.instantiate("track", {"v_x": 4.0, "G": 20000.0, "tau_drive": 800.0})
            try:
                track.initialize()
                track.step(0.0, 1e-3)
                outputs.append(track.get("F_L", "omega_drive"))
            finally:
                track.free()
        assert outputs[0] == outputs[1] and outputs[0][0] != 0.0
        assert first.unzip_dir in files.in_use()
    with FmuFile(path) as third:
        assert third.unzip_dir == first.unzip_dir  # kept for the process, not extracted again


def test_every_instance_gives_its_fmi_functions_fmpys_signatures(built_fmus):
    with FmuFile(built_fmus["TrackModule"]) as fmu:
        for interface, fmpy_class in (("CoSimulation", FMU2Slave), ("ModelExchange", FMU2Model)):
            instances = [fmu.instantiate(f"track_{k}", interface=interface) for k in range(2)]
            try:
                own = fmpy_class(guid=fmu.model_description.guid, unzipDirectory=fmu.unzip_dir,
                                 modelIdentifier="TrackModule", instanceName="fmpy's")
                for instance in instances:
                    functions = instance.slave._functions
                    assert sorted(functions) == sorted(own._functions)
                    for name, function in own._functions.items():
                        mine = functions[name]
                        assert (mine.argnames, mine.argtypes, mine.restype) == (
                            function.argnames, function.argtypes, function.restype), name
                        assert mine is getattr(instance.slave.dll, name)  # its own library's function
                own.freeLibrary()
            finally:
                for instance in instances:
                    instance.free()


def test_a_file_rewritten_with_the_same_size_and_time_is_extracted_and_read_afresh(tmp_path):
    path = write_zip(tmp_path / "a.zip", "one")
    with files.extract(path) as before:
        assert content(before.folder) == "one"
    assert files.read_once(path, read_content) == "one"
    times = os.stat(path).st_mtime_ns
    write_zip(path, "two")
    os.utime(path, ns=(times, times))
    with files.extract(path) as after:
        assert after.folder != before.folder and content(after.folder) == "two"
    assert files.read_once(path, read_content) == "two"
    assert content(before.folder) == "one"  # nobody's file was changed under them


def test_idle_extractions_beyond_the_kept_number_are_removed_but_never_a_held_one(tmp_path):
    held = files.extract(write_zip(tmp_path / "held.zip", "held"))
    folders = []
    for k in range(files.KEPT + 3):
        with files.extract(write_zip(tmp_path / f"{k}.zip", str(k))) as extraction:
            folders.append(extraction.folder)
    assert [os.path.isdir(f) for f in folders[:3]] == [False] * 3
    assert all(os.path.isdir(f) for f in folders[3:])
    assert content(held.folder) == "held"
    held.close()
    again = files.extract(tmp_path / "0.zip")  # removed, so extracted anew
    assert again.folder != folders[0] and content(again.folder) == "0"
    again.close()


_PROCESS = textwrap.dedent("""
    import os, sys
    from cosim import files
    extraction = files.extract(sys.argv[1])
    root = os.path.dirname(extraction.folder)
    child = os.fork()
    if child == 0:  # a child with its own cache and folder, exiting through Python's exit
        with files.extract(sys.argv[1]) as own:
            print("child", os.path.dirname(own.folder), flush=True)
        sys.exit(0)
    os.waitpid(child, 0)
    print("parent", root, os.path.isdir(extraction.folder), flush=True)
""")


def test_the_process_folder_is_removed_at_exit_and_a_forked_child_leaves_its_parents(tmp_path):
    path = write_zip(tmp_path / "a.zip", "one")
    done = subprocess.run([sys.executable, "-c", _PROCESS, str(path)], capture_output=True, text=True,
                          timeout=120, cwd=Path(__file__).resolve().parents[1])
    assert done.returncode == 0, done.stderr
    lines = dict(line.split(" ", 1) for line in done.stdout.splitlines())
    child_root = lines["child"]
    parent_root, still_there = lines["parent"].split()
    assert child_root != parent_root
    assert still_there == "True"  # the child's exit removed its own folder only
    assert not os.path.exists(child_root) and not os.path.exists(parent_root)


def test_a_member_path_with_a_backslash_a_drive_or_an_up_is_refused_and_nothing_is_kept(tmp_path):
    for name in ("sub\\content.txt", "c:/content.txt", "/content.txt", "../content.txt", "sub/../../content.txt"):
        path = tmp_path / "bad.zip"
        with zipfile.ZipFile(path, "w") as package:
            package.writestr("good.txt", "good")
            package.writestr(name, "bad")
        before = set(Path(files._cache.root()).iterdir())
        with pytest.raises(ValueError, match=re.escape(name)):
            files.extract(path)
        assert set(Path(files._cache.root()).iterdir()) == before


def test_an_extraction_holds_the_binaries_of_this_platform_only(tmp_path):
    names = ["modelDescription.xml", "binaries/linux64/M.so", "binaries/win64/M.dll", "binaries/darwin64/M.dylib",
             "binaries/x86_64-linux/M.so", "binaries/x86_64-windows/M.dll", "resources/binaries/win64/data.txt"]
    path = tmp_path / "platforms.zip"
    with zipfile.ZipFile(path, "w") as package:
        for name in names:
            package.writestr(name, name)
    with files.extract(path) as extraction:
        held = sorted(p.relative_to(extraction.folder).as_posix() for p in Path(extraction.folder).rglob("*")
                      if p.is_file())
    assert files.PLATFORMS == ("linux64", "x86_64-linux")  # the machine the tests run on
    assert held == ["binaries/linux64/M.so", "binaries/x86_64-linux/M.so", "modelDescription.xml",
                    "resources/binaries/win64/data.txt"]
