"""The background worker: what the labels call for, and running it.

- `triggers.py` decides what to run: the jobs the labelling state asks for (GD baseline,
  qualified rows, pre-labels), queued once each, debounced;
- `training_sets.py`: which captures each row trains on, and the fingerprints of those labels;
- `run.py`: the worker's loop and one handler per job kind (`run_worker`, `HANDLERS`), which read
  what a job needs from the store and write its rows;
- `compute.py`: a job's compute, detector and samples in, model and evaluation out (no store),
  in the worker's process; `cluster.py` the same as Ray tasks on other machines;
- `settings.py`: the worker settings kept in the database (`doorqual jobs settings`).
"""
