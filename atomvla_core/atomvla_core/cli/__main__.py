"""`python -m atomvla_core.cli`: the `atomvla` command (what torchrun and the tests start)."""

from atomvla_core.cli import main

main()
