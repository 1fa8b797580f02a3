"""A local TORCS directory for this project's robot, beside Debian's ``torcs`` 1.3.7 install.

Nothing is written under /usr. ``build_robot`` compiles ``robot/comfort_scr.cpp`` against the
headers of TORCS's source package and lays out, under ``DIR`` (default
``$XDG_DATA_HOME/comfort-irl/torcs``, i.e. ``~/.local/share/comfort-irl/torcs``)::

    lib/       TORCS's library dir (-L): lib, modules and the system's drivers as symlinks,
               drivers/comfort_scr/comfort_scr.so (our robot)
    data/      TORCS's data dir (-D, the working directory of a race): the system's data as
               symlinks, tracks/CATEGORY/ symlinks plus tracks/comfort/NAME/NAME.xml (exports)
    build/     the compiler's include shim (tmath -> the source's libs/math) and build.json
    robot.json what was built from what (source digest, compiler command, TORCS version)

TORCS's own startup script (/usr/games/torcs) runs ``torcs-bin -l LOCAL -L LIB -D DATA`` from
the data dir with ``LD_LIBRARY_PATH=LIB/lib``; :mod:`comfort_irl.torcs.race` does the same
with our dirs and a per-race local dir (-l) under the run directory.

Headers: TORCS's source package (``apt-get source torcs``, needs ``deb-src`` lines in the apt
sources). ``find_source`` looks at ``--torcs-src``, ``$TORCS_SRC``, then ``DIR/src/torcs-*``;
``build_robot(fetch_source=True)`` runs ``apt-get source torcs`` in ``DIR/src`` when none is found.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from ..io import atomic_write_text, write_json

__all__ = ["TorcsError", "TorcsInstall", "system_torcs", "default_dir", "find_source", "build_robot",
           "local_dirs", "ROBOT", "SYSTEM_LIB", "SYSTEM_DATA", "SYSTEM_BIN", "MAX_CARS"]

ROBOT = "comfort_scr"
MAX_CARS = 10
SYSTEM_LIB = Path("/usr/lib/x86_64-linux-gnu/torcs")
SYSTEM_DATA = Path("/usr/share/games/torcs")
SYSTEM_BIN = SYSTEM_LIB / "torcs-bin"
CAR = "car1-trb1"  # the SCR championship's car; comfort_irl.sim.vehicle models it


class TorcsError(ValueError):
    """TORCS, its sources or the robot are missing or failed; the message says what to do."""


@dataclass(frozen=True)
class TorcsInstall:
    """Where a built local TORCS dir lives: root, lib (-L), data (-D) and the system's binary."""

    root: Path
    lib: Path
    data: Path
    binary: Path

    @property
    def robot_so(self) -> Path:
        return self.lib / "drivers" / ROBOT / f"{ROBOT}.so"


def default_dir() -> Path:
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "comfort-irl" / "torcs"


def system_torcs() -> tuple[Path, Path, Path]:
    """(torcs-bin, lib dir, data dir) of Debian's torcs package, or a TorcsError saying what is missing."""
    for p, what in ((SYSTEM_BIN, "the TORCS binary"), (SYSTEM_LIB / "lib" / "libtgf.so", "TORCS's libraries"),
                    (SYSTEM_DATA / "cars" / CAR, f"TORCS's car {CAR}")):
        if not p.exists():
            raise TorcsError(f"{what} is missing ({p}); install Debian's TORCS 1.3.7: apt-get install torcs")
    return SYSTEM_BIN, SYSTEM_LIB, SYSTEM_DATA


def find_source(torcs_src: str | Path | None = None, root: Path | None = None) -> Path | None:
    """The TORCS source tree with src/interfaces/robot.h, or None."""
    cands: list[Path] = []
    if torcs_src:
        cands.append(Path(torcs_src))
    if os.environ.get("TORCS_SRC"):
        cands.append(Path(os.environ["TORCS_SRC"]))
    if root is not None and (root / "src").is_dir():
        cands += sorted((root / "src").glob("torcs-*"))
    for c in cands:
        if (c / "src" / "interfaces" / "robot.h").is_file():
            return c
    if torcs_src:
        raise TorcsError(f"--torcs-src {torcs_src}: no src/interfaces/robot.h there (expected TORCS 1.3.7's source tree)")
    return None


def _fetch_source(root: Path) -> Path:
    if shutil.which("apt-get") is None:
        raise TorcsError("TORCS's headers are needed and apt-get is not available; pass --torcs-src DIR")
    dest = root / "src"
    dest.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["apt-get", "source", "torcs"], cwd=dest, capture_output=True, text=True)
    if r.returncode != 0:
        raise TorcsError("apt-get source torcs failed (are deb-src lines in the apt sources?): "
                         + (r.stderr.strip().splitlines() or ["?"])[-1])
    found = find_source(root=root)
    if found is None:
        raise TorcsError(f"apt-get source torcs left no source tree under {dest}")
    return found


def _robot_source() -> Path:
    return Path(str(resources.files("comfort_irl.torcs") / "robot" / f"{ROBOT}.cpp"))


def _symlink(target: Path, link: Path) -> None:
    if link.is_symlink() or link.exists():
        if link.is_symlink() and Path(os.readlink(link)) == target:
            return
        if link.is_dir() and not link.is_symlink():
            shutil.rmtree(link)
        else:
            link.unlink()
    link.symlink_to(target)


def local_dirs(root: Path) -> TorcsInstall:
    """Lay out (idempotently) ROOT/lib and ROOT/data from the system's TORCS (symlinks)."""
    binary, slib, sdata = system_torcs()
    lib, data = root / "lib", root / "data"
    for d in (lib / "drivers" / ROBOT, data / "tracks"):
        d.mkdir(parents=True, exist_ok=True)
    for name in ("lib", "modules"):
        _symlink(slib / name, lib / name)
    for drv in (slib / "drivers").iterdir():
        if drv.name != ROBOT:
            _symlink(drv, lib / "drivers" / drv.name)
    for entry in sdata.iterdir():
        if entry.name not in ("tracks", "drivers"):
            _symlink(entry, data / entry.name)
    (data / "drivers").mkdir(exist_ok=True)
    for drv in (sdata / "drivers").iterdir():
        if drv.name != ROBOT:
            _symlink(drv, data / "drivers" / drv.name)
    for cat in (sdata / "tracks").iterdir():
        _symlink(cat, data / "tracks" / cat.name)
    return TorcsInstall(root, lib, data, binary)


def robot_xml(n: int = MAX_CARS) -> str:
    """drivers/comfort_scr/comfort_scr.xml: one robot entry per index (car i: port BASE + i)."""
    rows = []
    for i in range(n):
        rows.append(f"""      <section name="{i}">
        <attstr name="name" val="comfort_scr {i}"/>
        <attstr name="desc" val="SCR client car on port BASE+{i}"/>
        <attstr name="team" val="comfort-irl"/>
        <attstr name="author" val="comfort-irl"/>
        <attstr name="car name" val="{CAR}"/>
        <attnum name="race number" val="{i + 1}"/>
        <attnum name="red" val="1.0"/><attnum name="green" val="0.5"/><attnum name="blue" val="0.0"/>
        <attstr name="type" val="robot"/>
        <attstr name="skill level" val="pro"/>
      </section>""")
    body = "\n".join(rows)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<!DOCTYPE params SYSTEM "../../config/params.dtd">
<params name="{ROBOT}" type="robotdef">
  <section name="Robots">
    <section name="index">
{body}
    </section>
  </section>
</params>
"""


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def build_robot(root: str | Path | None = None, torcs_src: str | Path | None = None, *, fetch_source: bool = True,
                cxx: str | None = None) -> TorcsInstall:
    """Compile the robot into ROOT/lib/drivers/comfort_scr/ and lay out the local dirs."""
    root = Path(root) if root else default_dir()
    root.mkdir(parents=True, exist_ok=True)
    inst = local_dirs(root)
    src = find_source(torcs_src, root)
    if src is None:
        if not fetch_source:
            raise TorcsError("TORCS's headers not found: pass --torcs-src DIR (the tree of `apt-get source torcs`)")
        src = _fetch_source(root)
    cxx = cxx or os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
    if not cxx:
        raise TorcsError("no C++ compiler found (apt-get install g++)")
    build = root / "build"
    (build / "inc").mkdir(parents=True, exist_ok=True)
    _symlink((src / "src" / "libs" / "math").resolve(), build / "inc" / "tmath")
    if not Path("/usr/include/plib/sg.h").exists():
        raise TorcsError("plib's headers are missing (/usr/include/plib/sg.h): apt-get install libplib-dev")
    cpp = _robot_source()
    out = inst.robot_so
    tmp = out.with_suffix(".so.tmp")
    cmd = [cxx, "-O2", "-fPIC", "-shared", "-Wall", "-Wno-unused-parameter", f"-I{build / 'inc'}"]
    cmd += [f"-I{src / 'src' / d}" for d in ("interfaces", "libs/tgf", "linux", "libs/robottools")]
    cmd += [str(cpp), "-o", str(tmp), f"-L{SYSTEM_LIB / 'lib'}", "-lrobottools", "-ltgf"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise TorcsError(f"compiling {cpp.name} failed:\n{r.stderr[-4000:]}")
    os.replace(tmp, out)
    (inst.data / "drivers" / ROBOT).mkdir(parents=True, exist_ok=True)  # read from the race's working dir
    atomic_write_text(inst.data / "drivers" / ROBOT / f"{ROBOT}.xml", robot_xml())
    write_json(root / "robot.json", {"robot": ROBOT, "source": str(cpp), "source_sha256": _digest(cpp),
                                     "torcs_src": str(src), "command": cmd, "so_sha256": _digest(out)})
    return inst


def load_install(root: str | Path | None = None) -> TorcsInstall:
    """The local TORCS dir built by :func:`build_robot`, or a TorcsError naming the build command."""
    root = Path(root) if root else default_dir()
    inst = TorcsInstall(root, root / "lib", root / "data", SYSTEM_BIN)
    if not inst.robot_so.is_file():
        raise TorcsError(f"no robot at {inst.robot_so}: run `comfort-irl torcs build --dir {root}` first")
    meta = json.loads((root / "robot.json").read_text())
    if meta.get("source_sha256") != _digest(_robot_source()):
        raise TorcsError(f"the robot at {inst.robot_so} was built from another comfort_scr.cpp: "
                         f"run `comfort-irl torcs build --dir {root}` again")
    system_torcs()
    return inst
