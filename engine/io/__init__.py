"""Files: the results format (HDF5 sweep files, with the checks every read makes) and the
ParaView snapshots of a running realisation."""
