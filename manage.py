#!/usr/bin/env python
"""Django's command-line utility for the FIL Cloud server (installed, the same is ``fil-cloud``)."""

from cloud_server.manage import main

if __name__ == "__main__":
    main()
