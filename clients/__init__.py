"""Programs users run against the horizon service (never torch).

* ``horizon stream`` (:mod:`clients.stream`): a video file, a folder of images or a camera, streamed
  over the websocket (:mod:`clients.session`), with an annotated video (:mod:`clients.annotate`), a
  results file and a trajectory plot (:mod:`clients.plot`), metrics against ground truth or
  label-free steadiness (:mod:`clients.evaluation`), and the lane lines' vanishing point
  (:mod:`clients.lanes`).
* ``horizon image`` (:mod:`clients.image`): one image through the REST endpoint.
* ``make demo`` / ``horizon demo`` (:mod:`clients.demo`): the service and the clients end to end on
  a synthetic drive, the committed dashcam clip and (when present) KITTI.

Frames come from :mod:`clients.sources`; the service's answers are parsed by :mod:`clients.results`.
From the library only its numpy core is used (:mod:`horizon.geometry`, :mod:`horizon.imaging`,
:mod:`horizon.metrics`, :mod:`horizon.data.labels`); the demo alone also uses the data builders
(:mod:`horizon.data.synth`, :mod:`horizon.data.kitti`) and starts the service
(:mod:`service.process`). ``tests/test_layout.py`` holds these rules.
"""

from __future__ import annotations
