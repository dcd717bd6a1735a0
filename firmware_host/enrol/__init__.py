"""Enrolment on the capture box: prompted sentences recorded with sound and picture in
sync (:mod:`~firmware_host.enrol.take`), the A/V offset measured from a click and a flash
(:mod:`~firmware_host.enrol.sync`), and the session of prompts, retakes and resumption
(:mod:`~firmware_host.enrol.session`) that ``tools/box/enrol.py`` runs."""
