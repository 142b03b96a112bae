"""The service's data layer: every read and write of the database goes through it.

* :mod:`.sweeps` -- the sweep catalogue's writes: submit, resume, cancel, the quotas;
* :mod:`.sweep_reads` -- its reads: a sweep's view and detail, listings, its grid and its results;
* :mod:`.tasks` -- the task state machine the workers drive: claim, heartbeat, complete,
  fail, release, and the reaper of expired leases;
* :mod:`.results` -- the result store: its rules (checksums, conflicts, setting damaged
  rows aside) and its reads;
* :mod:`.workers` -- the worker registry;
* :mod:`.tokens` -- the per-user tokens (hashed);
* :mod:`.states` -- the states derived from the stored ones (a sweep's, a grid cell's,
  which are terminal), each in one place.

:class:`fraglab.service.queue.Queue` composes them over one
:class:`fraglab.service.db.Database` (connections, schema, the clock).
"""
