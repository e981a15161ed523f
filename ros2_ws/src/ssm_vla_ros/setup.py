from setuptools import find_packages, setup

PACKAGE = "ssm_vla_ros"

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
    description="What the robot stack and the simulator share: QoS profiles, the node runtime, action chunk "
                "messages and the Piper driver's command encoding.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
)
