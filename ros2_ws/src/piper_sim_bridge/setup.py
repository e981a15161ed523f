from setuptools import find_packages, setup

PACKAGE = "piper_sim_bridge"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="SSM-VLA maintainers",
    maintainer_email="maintainers@ssm-vla.invalid",
    description="PyBullet stand-in for the AgileX Piper behind its ROS 2 driver's interface.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": ["sim_bridge = piper_sim_bridge.sim_bridge_node:main"],
        # its nodes' parameters, for `ssm-vla graph --params` (which cannot import the sim: it sits above)
        "ssm_vla.node_parameters": ["piper_sim_bridge = piper_sim_bridge.parameters:NODE_PARAMETERS"],
        # its own `ssm-vla` subcommands (name = module with register(subparsers, common)): see cli/main.py
        "ssm_vla.cli": ["check-tasks = piper_sim_bridge.check_tasks_command:register"],
    },
)
