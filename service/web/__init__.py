"""The service's web pages: server-rendered (Jinja2) views of the store on the API's origin, one
``APIRouter`` per group of pages, included by :mod:`fraglab.service.app`:

* :mod:`.sweeps` -- ``/`` (the sweeps), ``/sweeps/{id}`` (one sweep), its figures, its cancel form;
* :mod:`.realisation` -- a grid point's realisations and one realisation's pictures;
* :mod:`.workers` -- ``/workers``;
* :mod:`.submit` -- ``/submit``, the grid flags of `fraglab submit` (login + CSRF);
* :mod:`.account` -- ``/login``, ``/logout``;
* :mod:`.pages` -- what they share: templates, security headers, CSRF, the login cookie.

Reads follow the API's read-auth rule (:mod:`fraglab.service.deps`); a page a reader may not
see shows the login form (401).  The pages work without JavaScript; ``static/live.js`` only
refreshes the live parts (``?fragment=...``).
"""
