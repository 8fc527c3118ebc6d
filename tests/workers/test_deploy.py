"""docker-compose.yml, the Dockerfile and .env.example: valid, and naming only what exists.

No Docker engine runs here, so nothing is built or started. A real Compose parser (Debian's
``docker-compose``, or the ``docker compose`` plugin where it is installed) resolves the file
with a filled-in copy of .env.example; the resolved services are then checked against the
repository: every command is one the image really has and every option one it accepts (parsed
by the same argparse/click parsers that will run in the containers), every path exists, every
named volume is declared, every published port is on loopback. .env.example has no usable
secret: compose refuses its empty ones, the backend refuses its placeholders.
"""

import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import click
import pytest
import yaml  # type: ignore[import-untyped]
from ray.scripts.scripts import cli as ray_cli

from backend.settings import check_secret
from workers.cli import parser as worker_parser

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker-compose.yml"
DOCKERFILE = ROOT / "Dockerfile"
ENV_EXAMPLE = ROOT / ".env.example"
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())

#: Commands that come with a service's own image rather than with our project.
IMAGE_COMMANDS = {"postgres:16": {"pg_isready"}}


def compose_command() -> list[str]:
    """A Compose CLI that can parse files without an engine."""
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    if shutil.which("docker"):
        probe = subprocess.run(["docker", "compose", "version"], capture_output=True)
        if probe.returncode == 0:
            return ["docker", "compose"]
    pytest.fail(
        "no Compose parser: install Debian's docker-compose (apt-get install -y docker-compose)"
    )


def env_example() -> dict[str, str]:
    values = {}
    for line in ENV_EXAMPLE.read_text().splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            name, _, value = line.partition("=")
            values[name.strip()] = value.strip()
    return values


def compose_config(env: dict[str, str], tmp_path: Path, quiet: bool = False) -> Any:
    env_file = tmp_path / "compose.env"
    env_file.write_text("".join(f"{k}={v}\n" for k, v in env.items()))
    args = [*compose_command(), "--project-directory", str(ROOT), "--env-file", str(env_file)]
    args += ["-f", str(COMPOSE), "config", *(["-q"] if quiet else [])]
    return subprocess.run(args, capture_output=True, text=True, cwd=tmp_path)


def filled_env() -> dict[str, str]:
    """.env.example with every secret given a value, as a user's .env would be."""
    return {k: v or f"value-of-{k.lower()}" for k, v in env_example().items()}


@pytest.fixture(scope="module")
def services(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The services as Compose resolves them (anchors merged, variables interpolated)."""
    done = compose_config(filled_env(), tmp_path_factory.mktemp("compose"))
    assert done.returncode == 0, done.stderr
    resolved: dict[str, Any] = yaml.safe_load(done.stdout)
    assert set(resolved["volumes"]) == {"postgres-data", "swarmdeck-data"}
    services: dict[str, Any] = resolved["services"]
    return services


def commands(argv: list[str]) -> list[list[str]]:
    """The commands in a service's command or healthcheck (``sh -c`` scripts split at &&)."""
    if argv[:2] == ["sh", "-c"]:
        return [
            shlex.split(part.strip().removeprefix("exec ").strip()) for part in argv[2].split("&&")
        ]
    if argv and argv[0] == "CMD-SHELL":
        return [shlex.split(argv[1])]
    if argv and argv[0] == "CMD":
        return [argv[1:]]
    return [argv]


def serve_options() -> set[str]:
    """The options ``swarmdeck serve`` accepts, from its own --help."""
    done = subprocess.run(
        [sys.executable, "-m", "backend", "--help"], capture_output=True, text=True, check=True
    )
    return set(re.findall(r"(--[a-z][a-z-]*)", done.stdout))


def check_command(argv: list[str], image: str) -> None:
    """Fails unless the image has this command and it accepts these arguments."""
    name, args = argv[0], argv[1:]
    if name in IMAGE_COMMANDS.get(image, set()):
        return
    assert image == "swarmdeck:latest", f"{argv}: not a command of {image}"
    if name == "swarmdeck":
        assert "swarmdeck" in PYPROJECT["project"]["scripts"]
        subcommand, rest = args[0], args[1:]
        assert subcommand in PYPROJECT["project"]["entry-points"]["swarmdeck.commands"]
        if subcommand == "worker":
            try:
                worker_parser().parse_args(rest)
            except SystemExit:
                pytest.fail(f"swarmdeck worker refuses {rest}")
        else:
            options = {a.split("=")[0] for a in rest if a.startswith("--")}
            assert options <= serve_options(), f"swarmdeck serve has no {options}"
    elif name == "ray":
        command = ray_cli.commands[args[0]]
        try:
            command.make_context(args[0], list(args[1:]))
        except click.ClickException as err:
            pytest.fail(f"ray {args[0]} refuses {args[1:]}: {err}")
    elif name == "python":
        assert args[0] == "-c"
        compile(args[1], "<healthcheck>", "exec")
    else:
        pytest.fail(f"{argv}: unknown command")


def test_compose_parses_the_file_with_a_filled_in_env(services: dict[str, Any]) -> None:
    assert set(services) == {"postgres", "backend", "ray-head", "ray-worker", "worker"}


def test_every_command_exists_and_accepts_its_arguments(services: dict[str, Any]) -> None:
    for name, service in services.items():
        image = service["image"]
        found = commands(service.get("command", []))
        found += commands(service.get("healthcheck", {}).get("test", []))
        for argv in found:
            if argv:
                check_command(argv, image)
        assert name == "postgres" or "build" in service  # our image is built, not pulled


def test_the_build_and_the_volumes_are_this_repository_s(services: dict[str, Any]) -> None:
    for service in services.values():
        if "build" in service:
            assert Path(service["build"]["context"]).resolve() == ROOT
            assert (ROOT / service["build"].get("dockerfile", "Dockerfile")).is_file()
        for volume in service.get("volumes", []):
            source = volume.split(":")[0]
            assert source in {"postgres-data", "swarmdeck-data"}, f"bind mount {source}"


def test_the_stack_waits_for_what_it_needs(services: dict[str, Any]) -> None:
    healthy = {"condition": "service_healthy"}
    assert services["backend"]["depends_on"] == {"postgres": healthy}
    assert services["worker"]["depends_on"] == {"backend": healthy, "ray-head": healthy}
    assert services["ray-worker"]["depends_on"] == {"ray-head": healthy}
    for name in ("postgres", "backend", "ray-head"):
        assert services[name]["healthcheck"]["test"]
    assert "/api/health" in " ".join(services["backend"]["healthcheck"]["test"])
    assert services["backend"]["environment"]["DATABASE_URL"].startswith("postgresql://")
    assert "http://backend:8000" in services["worker"]["command"][2]


def test_published_ports_are_on_loopback(services: dict[str, Any]) -> None:
    published = [port for s in services.values() for port in s.get("ports", [])]
    assert published == ["127.0.0.1:8000:8000/tcp"] or published == ["127.0.0.1:8000:8000"]


def test_the_worker_scales(services: dict[str, Any]) -> None:
    for name in ("worker", "ray-worker"):
        assert "container_name" not in services[name]  # --scale needs generated names
        assert not services[name].get("ports")


def test_env_example_names_every_variable_the_compose_file_reads() -> None:
    used = set(re.findall(r"\$\{([A-Z_][A-Z0-9_]*)", COMPOSE.read_text()))
    assert used <= set(env_example()), used - set(env_example())


def test_env_example_has_no_usable_secret(tmp_path: Path) -> None:
    example = env_example()
    for name in ("SWARMDECK_ADMIN_TOKEN", "SWARMDECK_WORKER_TOKEN"):
        with pytest.raises(ValueError, match="refusing a placeholder"):
            check_secret(name, example[name])
    for name in ("POSTGRES_PASSWORD", "RAY_AUTH_TOKEN"):
        assert example[name] == ""
        done = compose_config({**filled_env(), name: ""}, tmp_path, quiet=True)
        assert done.returncode != 0
        assert f"set {name} in .env" in done.stderr
    assert ".env" in (ROOT / ".dockerignore").read_text().split()


def dockerfile_lines() -> list[str]:
    text = DOCKERFILE.read_text().replace("\\\n", " ")
    return [line.strip() for line in text.splitlines() if line.strip() and line[0] != "#"]


def test_the_dockerfile_copies_only_what_exists() -> None:
    copies = [shlex.split(line)[1:] for line in dockerfile_lines() if line.startswith("COPY")]
    assert copies
    for args in copies:
        if args[0].startswith("--from="):
            continue
        for source in args[:-1]:
            assert (ROOT / source).exists(), f"COPY {source}: not in the repository"


def test_the_dockerfile_installs_the_project_with_its_pins() -> None:
    runs = " ".join(line for line in dockerfile_lines() if line.startswith("RUN"))
    extras = re.search(r"pip install -e '\.\[([a-z,]+)\]'", runs)
    assert extras is not None
    declared = set(PYPROJECT["project"]["optional-dependencies"])
    assert set(extras.group(1).split(",")) <= declared, "an extra pyproject.toml lacks"
    torch_pin = next(d for d in PYPROJECT["project"]["dependencies"] if d.startswith("torch"))
    assert f'pip install --index-url "${{TORCH_INDEX_URL}}" {torch_pin}' in runs
    cmd = next(line for line in dockerfile_lines() if line.startswith("CMD"))
    assert cmd.startswith('CMD ["swarmdeck"')
