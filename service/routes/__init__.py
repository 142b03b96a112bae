"""The REST API under ``/api/v1``, one ``APIRouter`` per group of endpoints::

    GET  /api/v1/health                   liveness + queue counts (always open)          service.py
    GET  /api/v1/workers                  the worker registry                            workers.py
    POST /api/v1/sweeps                   submit (token)   -> 201 new, 200 existing      sweeps.py
    GET  /api/v1/sweeps                   list                                           sweeps.py
    GET  /api/v1/sweeps/{id}              counts per state, progress, rate, ETA, running tasks, errors
    POST /api/v1/sweeps/{id}/cancel       cancel (the owner's token or an admin token; 403 otherwise)
    GET  /api/v1/sweeps/{id}/results.h5   HDF5 mass distributions (partial while running)  results.py
    GET  /api/v1/sweeps/{id}/summary      the analysis table as JSON                     results.py

Access follows :mod:`fraglab.service.deps`; every error is the JSON body of
:mod:`fraglab.service.schemas`; the OpenAPI schema documents every status of every operation
(:mod:`fraglab.service.openapi`).  :mod:`fraglab.service.app` assembles them.
"""
