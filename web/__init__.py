"""The browser demo (viser): ``python web/app.py``; see web/README.md."""
