"""`python -m vkdps ...` runs the `vkdps` command."""
from ._cli import main

main()
