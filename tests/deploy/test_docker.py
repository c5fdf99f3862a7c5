"""The container deployment, checked without a Docker engine: the compose file parses and is
consistent with Settings, every path the Dockerfiles COPY exists, their install step is
docker/install.sh (run here with DRY_RUN=1, and for real where it must stop before pip), the
entrypoint turns secret files into the variables, and the server image's package list both
matches pyproject and suffices: the API imports with every other pyproject dependency blocked.
The images built and the stack run: tests/deploy/stack.py (`make deploy-test`)."""

from __future__ import annotations

import importlib.metadata as md
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import yaml
from packaging.requirements import Requirement

from server.settings import Settings

REPO = Path(__file__).resolve().parents[2]
DOCKER = REPO / "docker"
COMPOSE = DOCKER / "compose.yaml"
WORKER_ONLY_MODULES = ("torch", "numba", "cv2", "scipy", "skimage")
# what docker/entrypoint.sh reads from NAME_FILE into NAME
ENTRYPOINT_FILE_VARS = ("PGPASSWORD", "AUTOLABEL_TOKENS")


def _pyproject_deps() -> dict[str, Requirement]:
    data = tomllib.loads((REPO / "pyproject.toml").read_text())
    reqs = [Requirement(d) for d in data["project"]["dependencies"]]
    return {r.name.lower(): r for r in reqs}


def _requirements(path: Path) -> dict[str, Requirement]:
    lines = [ln.split("#", 1)[0].strip() for ln in path.read_text().splitlines()]
    reqs = [Requirement(ln) for ln in lines if ln]
    return {r.name.lower(): r for r in reqs}


def _dockerfile(path: Path) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) with continuation lines joined and comments dropped."""
    out: list[tuple[str, str]] = []
    buf = ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not buf and (not line or line.startswith("#")):
            continue
        if line.endswith("\\"):
            buf += line[:-1] + " "
            continue
        buf += line
        word, _, rest = buf.partition(" ")
        out.append((word.upper(), rest.strip()))
        buf = ""
    return out


def _compose() -> dict:  # type: ignore[type-arg]
    return yaml.safe_load(COMPOSE.read_text())


def _settings_env_names() -> set[str]:
    return {f"AUTOLABEL_{name.upper()}" for name in Settings.model_fields}


# --- compose -------------------------------------------------------------------------------


def _default(value: str) -> str:
    """A compose value with its ${VAR:-default} / ${VAR-default} substitutions defaulted."""
    return re.sub(r"\$\{[A-Z_]+:?-([^}]*)\}", r"\1", value)


def test_compose_services_and_healthchecks() -> None:
    c = _compose()
    # Debian's docker-compose 1.29 rejects a top-level `name` (the project comes from -p)
    assert set(c) == {"x-autolabel-env", "x-build-args", "services", "volumes", "secrets"}
    assert set(c["services"]) == {"db", "api", "worker", "rerun"}
    # the database image is a setting: the upstream PostGIS image unless told otherwise
    db_image = c["services"]["db"]["image"]
    assert db_image.startswith("${AUTOLABEL_DB_IMAGE:-") and _default(db_image).startswith(
        "postgis/postgis:"
    )
    assert c["services"]["db"]["stop_signal"] == "SIGINT"  # PostgreSQL's fast shutdown
    for name, svc in c["services"].items():
        assert "healthcheck" in svc and svc["healthcheck"]["test"], name
    worker = c["services"]["worker"]
    # `--scale worker=N` needs no fixed name and no host port per replica
    assert "container_name" not in worker and "ports" not in worker
    assert worker["depends_on"]["api"]["condition"] == "service_healthy"
    assert c["services"]["api"]["depends_on"]["db"]["condition"] == "service_healthy"


def test_compose_environment_names_are_settings_fields() -> None:
    c = _compose()
    fields = _settings_env_names()
    seen = set()
    for name, svc in c["services"].items():
        for key in svc.get("environment", {}) or {}:
            if key.startswith("AUTOLABEL_"):
                # NAME_FILE: the entrypoint reads the file into NAME (a Settings field)
                setting = key.removesuffix("_FILE")
                assert setting in fields, f"{name}: {key} is no Settings field"
                if key != setting:
                    assert setting in ENTRYPOINT_FILE_VARS, f"{name}: the entrypoint ignores {key}"
                seen.add(setting)
    # the deployment sets what a deployment must (the tokens through a secret file)
    assert {
        "AUTOLABEL_DATABASE_URL",
        "AUTOLABEL_DATA_DIR",
        "AUTOLABEL_TOKENS",
        "AUTOLABEL_DEVICE",
    } <= seen
    api, worker = c["services"]["api"]["environment"], c["services"]["worker"]["environment"]
    assert api["AUTOLABEL_DATABASE_URL"] == worker["AUTOLABEL_DATABASE_URL"]
    assert api["AUTOLABEL_DATA_DIR"] == worker["AUTOLABEL_DATA_DIR"] == "/data"
    # each service that reads the data dir mounts the same volume there
    for svc in ("api", "worker"):
        assert "data:/data" in c["services"][svc]["volumes"]
    # the values parse as Settings would read them (defaults substituted)
    # workers need no API tokens
    assert not any(k.startswith("AUTOLABEL_TOKENS") for k in worker)
    env = {k: _default(str(v)) for k, v in worker.items()}
    env["AUTOLABEL_TOKENS"] = json.dumps({"t": ["submit"]})
    # as the container reads them: from the environment
    code = "from server.settings import Settings; s = Settings(); print(s.device, s.batch_size, s.worker_processes, s.data_dir, s.tokens)"
    clean = {k: v for k, v in os.environ.items() if not k.startswith("AUTOLABEL_")}
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, env=clean | env, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["auto", "8", "1", "/data", "{'t':", "['submit']}"]


def test_compose_workers_label_with_the_shipped_model_by_default() -> None:
    """What a deployment labels with unless told otherwise: the shipped model (no oracle, no
    checkpoint), auto-accept on; the image carries the models and the calibrator (package data,
    checked again in the worker image's build) and warms numba for both label paths."""
    worker = _compose()["services"]["worker"]["environment"]
    env = {k: _default(str(v)) for k, v in worker.items()}
    assert env["AUTOLABEL_ORACLE"] == "false" and "AUTOLABEL_CHECKPOINT" not in env
    code = (
        "from server.settings import Settings; s = Settings(); "
        "print(s.oracle, s.checkpoint, s.auto_accept, s.recovery_every_s == Settings.model_fields['recovery_every_s'].default)"
    )
    clean = {k: v for k, v in os.environ.items() if not k.startswith("AUTOLABEL_")}
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, env=clean | env, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["False", "None", "True", "True"]
    from autolabel.confidence.calibrator import calibrator_path
    from autolabel.model.shipped import DEFAULT_MODEL, SHIPPED

    globs = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"
    ]["autolabel"]
    for path in [*SHIPPED.values(), calibrator_path(DEFAULT_MODEL)]:
        rel = path.relative_to(REPO / "autolabel")
        assert path.is_file() and any(rel.match(g) for g in globs), f"{rel} is not package data"
    runs = [a for i, a in _dockerfile(DOCKER / "Dockerfile.worker") if i == "RUN"]
    assert any("calibrator_path(DEFAULT_MODEL)" in a and "SHIPPED" in a for a in runs)
    (warm,) = [a for a in runs if "autolabel label" in a]
    labels = [c for c in warm.split("&&") if "autolabel label" in c]
    assert sorted("--oracle" in c for c in labels) == [False, True]


def test_compose_has_no_secret_values() -> None:
    c = _compose()
    for name, svc in c["services"].items():
        for key, value in (svc.get("environment", {}) or {}).items():
            if re.search(r"PASSWORD|TOKEN|SECRET", key) and not key.endswith("_FILE"):
                assert str(value).startswith("${"), f"{name}: {key} has a literal value"
        url = (svc.get("environment", {}) or {}).get("AUTOLABEL_DATABASE_URL", "")
        assert "@" not in url or ":" not in url.split("@")[0].removeprefix("postgresql://"), url
        for secret in svc.get("secrets", []):
            assert secret in c["secrets"], f"{name}: secret {secret} undefined"
    # the secrets are files outside version control and outside every build context
    assert set(c["secrets"]) == {"db_password", "api_tokens"}
    assert set(c["services"]["api"]["secrets"]) == {"db_password", "api_tokens"}
    tracked = subprocess.run(
        ["git", "ls-files", "docker"], cwd=REPO, capture_output=True, text=True
    ).stdout.split()
    assert not any(t.startswith("docker/secrets/") for t in tracked), tracked
    dockerignore = (REPO / ".dockerignore").read_text().split()
    for secret in c["secrets"].values():
        default = _default(secret["file"])
        ignored = subprocess.run(["git", "check-ignore", "-q", str(DOCKER / default)], cwd=REPO)
        assert ignored.returncode == 0, f"{default} is not git-ignored"
        assert str((DOCKER / default).parent.relative_to(REPO)) in dockerignore


def test_compose_paths_and_ports() -> None:
    c = _compose()
    for name in ("api", "worker", "rerun"):
        build = c["services"][name]["build"]
        context = (DOCKER / build["context"]).resolve()
        assert context == REPO, name
        assert (context / build["dockerfile"]).is_file(), name
    api = c["services"]["api"]
    container_ports = {p.rsplit(":", 1)[1] for p in api["ports"]}
    # published on loopback unless the deployment opens it
    for svc in ("api", "rerun"):
        for p in c["services"][svc]["ports"]:
            assert _default(p).startswith("127.0.0.1:"), p
    cmd = dict(_dockerfile(DOCKER / "Dockerfile.server"))["CMD"]
    argv = json.loads(cmd)
    assert argv[:2] == ["autolabel", "serve"] and argv[argv.index("--workers") + 1] == "0"
    assert "--no-rerun" in argv  # the hub is its own service
    assert (
        "--no-rerun"
        in subprocess.run(
            [sys.executable, "-m", "autolabel.cli", "serve", "--help"],
            cwd=REPO,
            capture_output=True,
            text=True,
        ).stdout
    )
    assert {argv[argv.index("--port") + 1]} == container_ports
    assert f"127.0.0.1:{argv[argv.index('--port') + 1]}/healthz" in " ".join(
        api["healthcheck"]["test"]
    )
    worker = c["services"]["worker"]["environment"]
    grpc = worker["AUTOLABEL_RERUN_GRPC_URL"]
    rerun = c["services"]["rerun"]["command"]
    assert f"rerun:{rerun[rerun.index('--port') + 1]}/proxy" in grpc
    gpu = yaml.safe_load((DOCKER / "compose.gpu.yaml").read_text())
    dev = gpu["services"]["worker"]["deploy"]["resources"]["reservations"]["devices"][0]
    assert dev["driver"] == "nvidia" and "gpu" in dev["capabilities"]


# --- Dockerfiles ---------------------------------------------------------------------------


def _stages(steps: list[tuple[str, str]]) -> list[list[tuple[str, str]]]:
    """The Dockerfile's stages, each from its FROM on (the ARGs before the first FROM dropped)."""
    stages: list[list[tuple[str, str]]] = []
    for ins, args in steps:
        if ins == "FROM":
            stages.append([])
        if stages:
            stages[-1].append((ins, args))
    return stages


@pytest.mark.parametrize(
    "name,role", [("Dockerfile.server", "server"), ("Dockerfile.worker", "worker")]
)
def test_dockerfile_copies_existing_paths_and_runs_as_non_root(name: str, role: str) -> None:
    steps = _dockerfile(DOCKER / name)
    copied: list[str] = []
    for ins, args in steps:
        if ins == "COPY":
            *srcs, _dest = shlex.split(args)
            if srcs[0].startswith("--from="):
                continue  # from an earlier stage, not the build context
            for src in srcs:
                assert not src.startswith("--"), f"{name}: COPY flags are not used here: {args}"
                if "*" in src or "[" in src:
                    continue  # a pattern may match nothing: the plain sources beside it must exist
                assert (REPO / src).exists(), f"{name}: COPY {src} does not exist"
                copied.append(src)
            assert any("*" not in src for src in srcs), f"{name}: COPY {args} may copy nothing"
        assert ins != "ADD", f"{name}: use COPY"
        if ins in ("ENV", "ARG"):
            assert not re.search(r"PASSWORD|TOKEN|SECRET", args.split("=")[0]), f"{name}: {args}"
    # the package's import roots are all in the image (setuptools' include list)
    include = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"][
        "packages"
    ]["find"]["include"]
    for pattern in include:
        assert pattern.rstrip("*") in copied, f"{name} misses package {pattern}"
    assert "pyproject.toml" in copied
    runtime, build, final = _stages(steps)
    assert runtime[0][1].endswith("AS runtime") and build[0][1] == "runtime AS build"
    assert final[0][1] == "runtime"  # the runtime stage + what the build stage installed
    # the build inputs and their arguments stay in the build stage: not in the final image's
    # layers, nor in its history
    assert "docker/build-inputs/README.md" in copied or "docker/build-inputs" in copied
    for ins, args in runtime + final:
        assert "build-inputs" not in args and "PIP_" not in args, f"{name}: {ins} {args}"
        assert ins != "ARG", f"{name}: ARG {args} outside the build stage"
    copies = [a for i, a in final if i == "COPY" and a.startswith("--from=")]
    assert copies[0] == "--from=build /opt/autolabel /opt/autolabel"
    if role == "worker":  # numba's kernels, compiled in the build stage
        assert copies[1:] == ["--from=build --chown=10001:10001 /opt/numba-cache /opt/numba-cache"]
        assert ("ENV", "NUMBA_CACHE_DIR=/opt/numba-cache") in final
    else:
        assert copies[1:] == []
    users = [args for ins, args in final if ins == "USER"]
    assert users and users[-1] not in ("root", "0"), name
    last_user = max(i for i, (ins, _) in enumerate(final) if ins == "USER")
    assert last_user < [i for i, (ins, _) in enumerate(final) if ins == "CMD"][0]
    assert any(ins == "HEALTHCHECK" for ins, _ in final)
    runs = " ".join(args for ins, args in build if ins == "RUN")
    # the one install step, the tested script: dependencies, then the package
    assert f"docker/install.sh {role}" in runs and "docker/install.sh package" in runs
    # both images share the runtime stage's layers
    other = "Dockerfile.worker" if role == "server" else "Dockerfile.server"
    assert _stages(_dockerfile(DOCKER / other))[0] == runtime


def test_db_dockerfile_runs_postgres_as_its_user() -> None:
    steps = _dockerfile(DOCKER / "Dockerfile.db")
    for ins, args in steps:
        if ins == "COPY":
            assert (REPO / shlex.split(args)[0]).exists(), args
    assert [a for i, a in steps if i == "USER"] == ["postgres"]
    assert ("STOPSIGNAL", "SIGINT") in steps
    assert ("VOLUME", "/var/lib/postgresql/data") in steps  # where the compose volume mounts
    install = " ".join(a for i, a in steps if i == "RUN")
    assert (
        "postgresql-${PG_MAJOR}-postgis-3" in install and "create_main_cluster = false" in install
    )


def test_worker_image_torch_pin_matches_pyproject() -> None:
    torch = _pyproject_deps()["torch"]
    (pin,) = [s.version for s in torch.specifier if s.operator == "=="]
    args = [a for ins, a in _dockerfile(DOCKER / "Dockerfile.worker") if ins == "ARG"]
    assert f"TORCH_VERSION={pin}" in args
    assert any(a.startswith("TORCH_INDEX_URL=") for a in args)


# --- install script and package lists --------------------------------------------------------


def _install(role: str, *, dry: bool = True, **env: str) -> subprocess.CompletedProcess[str]:
    base = {k: v for k, v in os.environ.items() if not k.startswith("PIP_")}
    return subprocess.run(
        ["sh", str(DOCKER / "install.sh"), role],
        env=dict(base, DRY_RUN="1" if dry else "0", SRC=str(REPO), PYTHON=sys.executable, **env),
        capture_output=True,
        text=True,
    )


def _dry_run(role: str, **env: str) -> list[list[str]]:
    r = _install(role, **env)
    assert r.returncode == 0, r.stderr
    return [shlex.split(line) for line in r.stdout.splitlines() if not line.startswith("#")]


def test_install_script_server_installs_no_torch() -> None:
    cmds = _dry_run("server", PIP_CERT="docker/build-inputs/ca-certificates.crt")
    assert len(cmds) == 1
    assert cmds[0][:4] == [sys.executable, "-m", "pip", "install"] and cmds[0][-2:] == [
        "-r",
        f"{REPO}/docker/requirements-server.txt",
    ]
    assert not any("torch" in w for c in cmds for w in c)
    (package,) = _dry_run("package")
    assert package[-2:] == ["--no-deps", str(REPO)]


def test_install_script_worker_takes_torch_from_the_wheelhouse_or_the_index_first() -> None:
    pin = str(next(iter(_pyproject_deps()["torch"].specifier)))
    version = pin.lstrip("=")
    # CPU: the wheel alone from the wheelhouse (no index, no dependencies), then pyproject's list
    r = _install("worker", TORCH_VERSION=version, WHEELHOUSE="docker/build-inputs/wheels")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    cmds = [shlex.split(ln) for ln in lines if not ln.startswith("#")]
    assert len(cmds) == 3
    wheel = cmds[0]
    assert {"--no-index", "--no-deps"} <= set(wheel) and wheel[-1] == f"torch{pin}"
    assert wheel[wheel.index("--find-links") + 1] == f"{REPO}/docker/build-inputs/wheels"
    assert cmds[1][-2] == "-r" and cmds[2][-2:] == ["pip", "check"]
    listed = [ln[2:] for ln in lines if ln.startswith("# ")]
    assert {str(r) for r in map(Requirement, listed)} == {
        str(r) for r in _pyproject_deps().values()
    }
    # GPU: torch from the given index, the wheelhouse unused
    cmds = _dry_run(
        "worker", TORCH_VERSION=version, TORCH_INDEX_URL="https://example.invalid/cu128"
    )
    assert cmds[0][-3:] == ["--index-url", "https://example.invalid/cu128", f"torch{pin}"]
    assert not any("build-inputs" in w for c in cmds for w in c)
    r = _install("worker")
    assert r.returncode != 0 and "TORCH_VERSION" in r.stderr
    assert _install("bogus").returncode == 2


def test_install_script_stops_at_once_naming_a_missing_build_input(tmp_path: Path) -> None:
    """For real (no dry run): a CA bundle or wheelhouse named but absent stops the build before
    pip runs, and the message names the build argument."""
    r = _install("server", dry=False, PIP_CERT="docker/build-inputs/no-such-ca.crt")
    assert r.returncode == 2 and "build argument PIP_CERT" in r.stderr, r.stderr
    assert "no-such-ca.crt" in r.stderr and r.stdout == ""
    cert = tmp_path / "ca.crt"
    cert.write_text("-----BEGIN CERTIFICATE-----\n")
    empty = tmp_path / "wheels"
    empty.mkdir()
    for wheelhouse in (str(empty), ""):
        r = _install(
            "worker", dry=False, PIP_CERT=str(cert), TORCH_VERSION="2.13.0", WHEELHOUSE=wheelhouse
        )
        assert r.returncode == 2 and "build argument WHEELHOUSE" in r.stderr, r.stderr
    r = _install("worker", dry=False, PIP_CERT="", TORCH_VERSION="2.13.0", WHEELHOUSE=str(empty))
    assert r.returncode == 2 and "WHEELHOUSE" in r.stderr  # an empty PIP_CERT is allowed


def test_entrypoint_reads_secret_files_into_the_environment(tmp_path: Path) -> None:
    (tmp_path / "pw").write_text("s3cret-pw\n")
    (tmp_path / "tokens").write_text('{"tok": ["submit"]}\n')
    env = dict(
        os.environ,
        PGPASSWORD_FILE=str(tmp_path / "pw"),
        AUTOLABEL_TOKENS_FILE=str(tmp_path / "tokens"),
    )
    code = "import os, json; print(json.dumps([os.environ['PGPASSWORD'], os.environ['AUTOLABEL_TOKENS']]))"
    r = subprocess.run(
        ["sh", str(DOCKER / "entrypoint.sh"), sys.executable, "-c", code],
        env=env,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == ["s3cret-pw", '{"tok": ["submit"]}']
    env["AUTOLABEL_TOKENS_FILE"] = str(tmp_path / "missing")
    r = subprocess.run(
        ["sh", str(DOCKER / "entrypoint.sh"), "true"], env=env, capture_output=True, text=True
    )
    assert r.returncode == 2 and "AUTOLABEL_TOKENS_FILE" in r.stderr


@pytest.mark.skipif(
    shutil.which("docker-compose") is None, reason="docker-compose 1.29 not installed"
)
def test_compose_file_is_read_by_docker_compose_1_29(tmp_path: Path) -> None:
    (tmp_path / "pw").write_text("x")
    (tmp_path / "tokens").write_text("{}")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("AUTOLABEL_", "PIP_"))}
    env.update(
        AUTOLABEL_DB_PASSWORD_FILE=str(tmp_path / "pw"),
        AUTOLABEL_API_TOKENS_FILE=str(tmp_path / "tokens"),
    )
    for files in (["compose.yaml"], ["compose.yaml", "compose.gpu.yaml"]):
        argv = ["docker-compose", "-p", "autolabel"]
        for f in files:
            argv += ["-f", str(DOCKER / f)]
        r = subprocess.run([*argv, "config"], env=env, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        resolved = yaml.safe_load(r.stdout)
        assert (
            resolved["services"]["worker"]["build"]["args"]["WHEELHOUSE"]
            == "docker/build-inputs/wheels"
        )
        assert resolved["services"]["api"]["ports"][0].startswith("127.0.0.1:8000:8000")


def test_server_requirements_are_pyproject_entries_without_worker_packages() -> None:
    project = _pyproject_deps()
    server = _requirements(DOCKER / "requirements-server.txt")
    for name, req in server.items():
        assert name in project, f"{name} is not a pyproject dependency"
        assert str(req) == str(project[name]), f"{req} != pyproject's {project[name]}"
    for banned in ("torch", "numba", "scipy", "opencv-python-headless", "scikit-image"):
        assert banned not in server


def _closure(names: set[str]) -> set[str]:
    """`names` and every distribution they require, transitively (installed metadata)."""
    seen: set[str] = set()
    todo = list(names)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        try:
            reqs = md.requires(name) or []
        except md.PackageNotFoundError:
            continue
        for line in reqs:
            req = Requirement(line)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                todo.append(req.name.lower().replace("_", "-"))
    return seen


def _modules_of(dists: set[str]) -> list[str]:
    out = []
    for module, owners in md.packages_distributions().items():
        if {o.lower() for o in owners} & dists and not module.startswith("_"):
            out.append(module)
    return sorted(out)


def test_server_imports_with_only_its_packages() -> None:
    """Block every pyproject dependency the server list leaves out, then build the app, import
    every route and the review re-logging, and parse `autolabel serve --help`; also: every
    pyproject dependency the API process imports is in the server list."""
    project = set(_pyproject_deps())
    server = set(_requirements(DOCKER / "requirements-server.txt"))
    # what the server image lacks: pyproject entries neither listed nor pulled in by the list
    blocked = _modules_of(project - _closure(server))
    assert set(WORKER_ONLY_MODULES) <= set(blocked), blocked
    code = f"""
import sys, importlib, importlib.abc, json, pkgutil, contextlib, io
BLOCKED = {blocked!r}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{{name}} is not in the server image")
sys.meta_path.insert(0, Block())
import server.app, server.api.routes
from server.settings import Settings
server.app.create_app(Settings(), database_url="dbname=unused")
for m in pkgutil.iter_modules(server.api.routes.__path__):
    importlib.import_module("server.api.routes." + m.name)
import server.db.migrate, server.db.embedded, autolabel.rerun_log, autolabel.geojson_export
from autolabel.cli import main
with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
    main(["serve", "--help"])
print(json.dumps(sorted({{m.split(".")[0] for m in sys.modules}})))
"""
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    imported = set(json.loads(r.stdout.splitlines()[-1]))
    dist_of = md.packages_distributions()
    used = {d.lower() for m in imported for d in dist_of.get(m, [])} & project
    have = _closure(server)
    assert used <= have, f"the API imports {sorted(used - have)} but the server image lacks them"
    assert "torch" not in imported


def test_deploy_test_script_parses_its_options() -> None:
    """tests/deploy/stack.py (`make deploy-test`) needs Docker to run; here: it imports and
    reads its options, and the Makefile target calls it."""
    r = subprocess.run(
        [sys.executable, str(REPO / "tests/deploy/stack.py"), "--help"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert "--throughput" in r.stdout and "--db-image" in r.stdout
    assert "tests/deploy/stack.py" in (REPO / "Makefile").read_text()
