"""config/*.yaml hold exactly the nodes' declared defaults and load as ROS parameter files.

docs/parameters.md is the tables' current rendering.
"""

import subprocess

import yaml

from conftest import REPO, load_script

write_param_yaml = load_script(REPO / "tools" / "write_param_yaml.py")


def test_param_files_match_the_parameter_tables():
    for node in write_param_yaml.YAML_NODES:
        specs = write_param_yaml.tables()[node]
        path = REPO / "config" / f"{node}.yaml"
        assert path.read_text() == write_param_yaml.render(node, specs), \
            f"{path} is stale: run .venv/bin/python tools/write_param_yaml.py"
        params = yaml.safe_load(path.read_text())[node]["ros__parameters"]
        assert params == {s.name: s.default for s in specs}


def test_parameter_doc_matches_the_parameter_tables():
    doc = REPO / "docs" / "parameters.md"
    assert doc.read_text() == write_param_yaml.render_doc(write_param_yaml.tables()), \
        f"{doc} is stale: run .venv/bin/python tools/write_param_yaml.py"


def test_parameter_doc_lists_every_parameter_with_its_description():
    text = (REPO / "docs" / "parameters.md").read_text()
    for node, specs in write_param_yaml.tables().items():
        section = text.split(f"## `{node}`", 1)[1].split("\n## ", 1)[0]
        for spec in specs:
            row = next((line for line in section.splitlines() if line.startswith(f"| `{spec.name}` |")), None)
            assert row is not None, f"{node}: {spec.name} missing from docs/parameters.md"
            assert spec.description.replace("|", "\\|") in row


def test_sim_joint_accepts_its_params_file(ros_env):
    from conftest import executable

    params = str(REPO / "config/sim_joint.yaml")
    result = subprocess.run([executable("sim_joint"), "--ros-args", "--params-file", params,
                             "-p", "duration:=0.2", "-p", "speed:=2.0"], env=ros_env, capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
