from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ssm_vla_policy"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/config", glob("config/*.xml") + glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="SSM-VLA maintainers",
    maintainer_email="maintainers@ssm-vla.invalid",
    description="SSM-VLA nodes for the AgileX Piper and the ssm-vla commands that need them.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "policy_node = ssm_vla_policy.nodes.policy_node:main",
            "executor = ssm_vla_policy.nodes.executor_node:main",
            "camera_ingest = ssm_vla_policy.nodes.camera_ingest_node:main",
            "recorder = ssm_vla_policy.nodes.recorder_node:main",
            "robot_state = ssm_vla_policy.nodes.robot_state_node:main",
        ],
        "ssm_vla.node_parameters": ["ssm_vla_policy = ssm_vla_policy.parameters:NODE_PARAMETERS"],
        # The `ssm-vla` commands that need ROS; the host and the ROS-free commands are in ssm_vla.cli (models/).
        "ssm_vla.cli": [
            "bench = ssm_vla_policy.cli.bench_commands:register",
            "collect = ssm_vla_policy.cli.collect_command:register",
            "compare = ssm_vla_policy.cli.compare_command:register",
            "demo = ssm_vla_policy.cli.graph_commands:register_demo",
            "doctor = ssm_vla_policy.cli.doctor:register",
            "eval = ssm_vla_policy.cli.eval_command:register",
            "faults = ssm_vla_policy.cli.faults_command:register",
            "graph = ssm_vla_policy.cli.graph_commands:register_graph",
            "launch = ssm_vla_policy.cli.graph_commands:register_launch",
        ],
    },
)
