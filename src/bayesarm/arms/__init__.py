"""Arms: what every engine asks of an arm (:mod:`.serial`), joint tables in three DH
conventions (:mod:`.dh`), and URDF chains (:mod:`.urdf`)."""
