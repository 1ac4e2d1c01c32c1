"""FIL Cloud server: the Django project (filled by the cloud server issue)."""
