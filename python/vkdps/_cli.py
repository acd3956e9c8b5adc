"""The `vkdps` command installed with the package: the same binary the C++ build makes,
shipped in the package (vkdps/bin/vkdps) so that pip puts it on the environment's PATH."""
import os
import sys


def main():
    binary = os.path.join(os.path.dirname(os.path.abspath(__file__)), "bin", "vkdps")
    if not os.access(binary, os.X_OK):
        sys.exit(f"vkdps: {binary} is missing: the package was installed without its command")
    os.execv(binary, [binary] + sys.argv[1:])


if __name__ == "__main__":
    main()
