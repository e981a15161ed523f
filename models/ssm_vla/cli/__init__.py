"""The `ssm-vla` command-line tool. This package holds the host (`main`), the conventions every command follows
(`output`) and the commands that need no ROS (dataset, train, lam, vla), so a pip install of `ssm-vla-models`
alone gives a working `ssm-vla` for data and training. The ROS packages add their commands through the
`ssm_vla.cli` entry-point group."""
