"""Build the railcosim FMUs with pythonfmu — the one place that knows how.

Each unit lives in its own folder (``fmus/track_train``, ``fmus/catenary_pantograph``)
with a slave script named after the model (``TrackTrain.py``), a physics package
with a unique name, a ``requirements.txt`` and a ``README.md``.  The FMU is staged
in a temporary folder as::

    <Model>.py               the Fmi2Slave script (unique module name)
    <model lower>_fmi.py     copy of fmus/fmi_support.py under a unique name
    <physics package>/       the unit's numpy/scipy physics
    requirements.txt         for ``pythonfmu deploy``

and zipped by ``pythonfmu.builder.FmuBuilder`` with get/set and serialisation of
the FMU state enabled.  ``cached_fmu`` keeps built FMUs in a cache keyed by a
hash of every source file, so a change of any source rebuilds the FMU.

Usage: ``python -m fmus.build [DEST]`` writes both FMUs into DEST (default ".").
"""
from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Iterable, Optional

HERE = Path(__file__).resolve().parent
#: revision of what ``build_fmu`` puts into an FMU besides the sources (part of the cache
#: key): 2 = with the sources' bytecode (``_add_bytecode``)
BUILD_REVISION = 2


@dataclass(frozen=True)
class UnitSource:
    """Where the sources of one FMU are and what its parts are called."""

    model_name: str                  # FMI modelName / modelIdentifier / script stem
    directory: Path                  # folder holding the script
    physics_package: Optional[str]   # unique package name inside the FMU (or None)

    @property
    def support_module(self) -> str:
        return f"{self.model_name.lower()}_fmi"

    def files(self) -> Iterable[Path]:
        """Every source file that goes into the FMU (sorted, no caches)."""
        yield HERE / "fmi_support.py"
        yield self.directory / f"{self.model_name}.py"
        for name in ("requirements.txt", "README.md"):
            if (self.directory / name).exists():
                yield self.directory / name
        yield from sorted(self.directory.glob("*.png"))
        if self.physics_package:
            package = self.directory / self.physics_package
            for path in sorted(package.rglob("*")):
                if path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc":
                    yield path


UNITS: Dict[str, UnitSource] = {
    "TrackTrain": UnitSource("TrackTrain", HERE / "track_train", "tracktrain_physics"),
    "CatenaryPantograph": UnitSource("CatenaryPantograph", HERE / "catenary_pantograph",
                                     "catenary_physics"),
}


class BuildError(RuntimeError):
    """An FMU could not be built (missing source, bad destination)."""


def _unit(name: "str | UnitSource") -> UnitSource:
    if isinstance(name, UnitSource):
        return name
    try:
        return UNITS[name]
    except KeyError:
        raise BuildError(f"unknown unit {name!r}: allowed are {', '.join(UNITS)}") from None


def safe_path(path: Path, what: str) -> Path:
    """Refuse paths that make pythonfmu FMUs crash on instantiate ('+' or non-ASCII)."""
    text = str(Path(path).resolve())
    if "+" in text or not text.isascii():
        raise BuildError(f"{what} {text!r} contains '+' or non-ASCII characters, on which "
                         "pythonfmu FMUs crash when instantiated: choose another folder")
    return Path(text)


def source_hash(name: str) -> str:
    """SHA-256 over the unit's sources, the pythonfmu version, the build recipe's revision
    and the interpreter's bytecode tag (the FMU carries bytecode for it) (hex, 16 chars)."""
    import pythonfmu

    unit = _unit(name)
    digest = hashlib.sha256(f"pythonfmu {pythonfmu.__version__}\nbuild {BUILD_REVISION} "
                            f"{sys.implementation.cache_tag}\n".encode())
    script = unit.directory / f"{unit.model_name}.py"
    if not script.is_file():
        raise BuildError(f"source of {unit.model_name} missing: {script}")
    for path in unit.files():
        digest.update(str(path.relative_to(path.parents[1])).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _stage(unit: UnitSource, staging: Path) -> Path:
    script = unit.directory / f"{unit.model_name}.py"
    package = unit.directory / unit.physics_package if unit.physics_package else None
    for path in (script, package):
        if path is not None and not path.exists():
            raise BuildError(f"source of {unit.model_name} missing: {path}")
    shutil.copy2(script, staging / script.name)
    shutil.copy2(HERE / "fmi_support.py", staging / f"{unit.support_module}.py")
    if package is not None:
        shutil.copytree(package, staging / unit.physics_package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    requirements = unit.directory / "requirements.txt"
    if requirements.exists():
        shutil.copy2(requirements, staging / "requirements.txt")
    return staging / script.name


def build_fmu(name: "str | UnitSource", dest_dir: os.PathLike | str) -> Path:
    """Build the FMU of unit ``name`` (a built-in unit's name, or any ``UnitSource``
    laid out the same way) into ``dest_dir``; returns the FMU path.

    The FMU is written under a temporary name and renamed, so an interrupted build
    never leaves a truncated FMU behind.
    """
    from pythonfmu.builder import FmuBuilder

    unit = _unit(name)
    dest_dir = safe_path(Path(dest_dir), "FMU destination")
    dest_dir.mkdir(parents=True, exist_ok=True)
    target = dest_dir / f"{unit.model_name}.fmu"
    with tempfile.TemporaryDirectory(prefix="railcosim_stage_") as tmp:
        staging = Path(tmp) / "src"
        staging.mkdir()
        script = _stage(unit, staging)
        project_files = [p for p in staging.iterdir() if p != script]
        docs = Path(tmp) / "documentation"
        docs.mkdir()
        for path in [unit.directory / "README.md", *sorted(unit.directory.glob("*.png"))]:
            if path.exists():  # the unit's README and the figures it shows
                shutil.copy2(path, docs / path.name)
        out = Path(tmp) / "out"
        # pythonfmu imports the script to write the model description: keep that
        # import from leaking into (or being served from) this process's modules.
        saved_modules = set(sys.modules)
        saved_path = list(sys.path)
        try:
            built = FmuBuilder.build_FMU(
                script, dest=out, project_files=project_files, documentation_folder=docs,
                canGetAndSetFMUstate=True, canSerializeFMUstate=True,
                canHandleVariableCommunicationStepSize=True,
            )
        finally:
            for module in set(sys.modules) - saved_modules:
                if module.split(".")[0] in (unit.model_name, unit.support_module,
                                            unit.physics_package or unit.model_name):
                    del sys.modules[module]
            sys.path[:] = saved_path
        _add_bytecode(built)
        # a unique temporary name in the destination, then one atomic rename: builders
        # running at once never share a file, and each publishes a complete FMU
        handle, partial = tempfile.mkstemp(prefix=f".{unit.model_name}.fmu.", suffix=".partial",
                                           dir=dest_dir)
        os.close(handle)
        try:
            shutil.copyfile(built, partial)
            os.chmod(partial, 0o666 & ~_umask())
            os.replace(partial, target)
        except BaseException:
            Path(partial).unlink(missing_ok=True)
            raise
    return target


def _add_bytecode(fmu: Path) -> None:
    """Add the compiled bytecode of every Python file in the FMU's resources
    (``__pycache__/<name>.<tag>.pyc`` beside it, checked-hash: Python uses it only while
    the source's hash matches).  Every run extracts the FMU afresh, so without it each
    process compiled the unit's ~5000 lines again (~20 ms of its start-up).  A host on
    another Python version ignores them (its cache tag differs) and compiles as before."""
    import py_compile
    import zipfile

    tag = sys.implementation.cache_tag
    if tag is None:  # pragma: no cover - an implementation without bytecode caching
        return
    with tempfile.TemporaryDirectory(prefix="railcosim_pyc_") as tmp, \
            zipfile.ZipFile(fmu, "a", compression=zipfile.ZIP_DEFLATED) as archive:
        names = set(archive.namelist())
        for name in sorted(names):
            if not (name.startswith("resources/") and name.endswith(".py")):
                continue
            source = Path(tmp) / "source.py"
            source.write_bytes(archive.read(name))
            folder, _, file = name.rpartition("/")
            target = f"{folder}/__pycache__/{file[:-3]}.{tag}.pyc"
            if target in names:
                continue
            compiled = Path(tmp) / "compiled.pyc"
            try:
                py_compile.compile(str(source), cfile=str(compiled), dfile=name, doraise=True,
                                   invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH)
            except py_compile.PyCompileError:
                continue  # not valid for this Python: it is compiled (and fails) at import
            archive.write(compiled, target)


#: the vehicle FMU template that ``new_vehicle`` copies
VEHICLE_TEMPLATE = HERE / "vehicle_template" / "VehicleTemplate.py"


def _plugin_name(name: str) -> str:
    if not name.isidentifier() or not name.isascii() or name[0].islower() or name in UNITS:
        raise BuildError(f"model name {name!r} is not allowed: an ASCII Python class name "
                         f"starting with a capital letter, not {' or '.join(UNITS)}")
    return name


def new_vehicle(name: str, dest_dir: os.PathLike | str) -> Path:
    """Write ``<dest_dir>/<name>.py``: the vehicle template as model ``name`` (class,
    support-module import and description renamed), ready to edit and build."""
    name = _plugin_name(name)
    target = Path(dest_dir) / f"{name}.py"
    if target.exists():
        raise BuildError(f"{target} exists: choose another name or folder")
    text = VEHICLE_TEMPLATE.read_text(encoding="utf-8")
    text = text.replace("vehicletemplate_fmi", f"{name.lower()}_fmi")
    text = text.replace("class VehicleTemplate(", f"class {name}(")
    Path(dest_dir).mkdir(parents=True, exist_ok=True)
    target.write_text(text, encoding="utf-8")
    return target


def plugin_source(script: os.PathLike | str) -> UnitSource:
    """The UnitSource of a plug-in slave script ``<Name>.py`` (see ``build_plugin``)."""
    script = Path(script)
    if script.suffix != ".py" or not script.is_file():
        raise BuildError(f"{script}: no such slave script (a <ModelName>.py file)")
    name = _plugin_name(script.stem)
    text = script.read_text(encoding="utf-8")
    support = f"{name.lower()}_fmi"
    if "import UnitSlave as Fmi2Slave" not in text or f"from {support} import" not in text:
        raise BuildError(f"{script}: must import railcosim's slave helper as "
                         f"`from {support} import UnitSlave as Fmi2Slave` (it is staged into "
                         "the FMU under that name, unique to the model)")
    if f"class {name}(Fmi2Slave)" not in text:
        raise BuildError(f"{script}: must define `class {name}(Fmi2Slave):` (pythonfmu finds "
                         "the slave class by the script's name)")
    physics = f"{name.lower()}_physics"
    return UnitSource(name, script.parent.resolve(),
                      physics if (script.parent / physics).is_dir() else None)


def build_plugin(script: os.PathLike | str, dest_dir: os.PathLike | str) -> Path:
    """Build the FMU of a slave script written on railcosim's slave helper (e.g. from
    ``new_vehicle``): ``<Name>.py`` plus, if it exists, the package folder
    ``<name>_physics`` beside it; returns ``<dest_dir>/<Name>.fmu``."""
    source = plugin_source(script)
    try:
        return build_fmu(source, dest_dir)
    except BuildError:
        raise
    except Exception as exc:  # noqa: BLE001 - pythonfmu imports the script: any error
        raise BuildError(f"{script}: building {source.model_name}.fmu failed: "
                         f"{type(exc).__name__}: {exc}") from None
def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def build_all(dest_dir: os.PathLike | str) -> Dict[str, Path]:
    """Build every unit into ``dest_dir``."""
    return {name: build_fmu(name, dest_dir) for name in UNITS}


def cache_dir() -> Path:
    """The FMU cache: $RAILCOSIM_CACHE, else ~/.cache/railcosim, else the temp dir.

    The first candidate whose path is ASCII without '+' is used.
    """
    candidates = []
    if os.environ.get("RAILCOSIM_CACHE"):
        candidates.append(Path(os.environ["RAILCOSIM_CACHE"]))
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    candidates.append(Path(base) / "railcosim")
    candidates.append(Path(tempfile.gettempdir()) / "railcosim-cache")
    for candidate in candidates:
        try:
            return safe_path(candidate, "FMU cache")
        except BuildError:
            continue
    raise BuildError("no FMU cache folder with an ASCII path without '+': set RAILCOSIM_CACHE")


def cached_fmu(name: str, cache: Optional[Path] = None) -> Path:
    """Path of the FMU of ``name`` built from the current sources (built if needed)."""
    cache = safe_path(cache or cache_dir(), "FMU cache")
    folder = cache / f"{name}-{source_hash(name)}"
    target = folder / f"{name}.fmu"
    if not target.exists():  # concurrent builders each build, and publish atomically
        build_fmu(name, folder)
    return target


def main(argv: Optional[list] = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    dest = Path(argv[0]) if argv else Path(".")
    for name, path in build_all(dest).items():
        print(f"{name}: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
