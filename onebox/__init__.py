"""The whole system on one machine: a local cloud as real processes (``onebox.cloud.LocalCloud``:
gunicorn and a Celery worker, started through ``manage.py``), the embedded demo with its robots' fleet
(``fil-demo``), the cloud benchmark (``python -m onebox.cloud_bench``) and the one-run system benchmark
(``fil-bench``).

It talks to the cloud only as a user would, through its commands and HTTP, and never imports
``cloud_server`` or Django: the server is only what gunicorn and Celery run (tests/test_import_rules.py).
"""
