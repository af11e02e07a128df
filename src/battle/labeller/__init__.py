"""A person as PEBBLE's teacher: the queue of queries waiting for a person
(:mod:`~battle.labeller.queue`), the teacher a run asks (:mod:`~battle.labeller.teacher`), clips
rendered from simulator states (:mod:`~battle.labeller.clips`) and the local web page that
shows them (:mod:`~battle.labeller.server`, ``battle label serve RUN``)."""
