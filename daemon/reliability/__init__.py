"""Reliability figures a user can rerun: ``gaitsync faultcheck`` (the fault matrix),
``gaitsync soak`` (hours of random faults), ``gaitsync durability`` (SIGKILL, a full
disk, a stalling disk). All drive the real processes of ``gaitsync.demo.Processes``
(hub + emulator + daemon) over the userspace bus (``walk``), inject faults from the
emulator's list and the host's (``matrix``) and judge each against what
``csrc/gs_supervisor.h`` documents, from the daemon's and the emulator's logs
(``judge``)."""
