"""The wire: what travels between cpod's processes, and how.

The typed, bounded messages (:mod:`.messages`, MessagePack), the Zenoh key expressions (:mod:`.keys`), the
Ed25519 envelopes of the V2V maps (:mod:`.signing`) and the reasons a message is refused (:mod:`.rejections`),
the sessions and inboxes (:mod:`.transport`), the run's own router (:mod:`.router`), who is in a run
(:mod:`.roster`) and the signed liveliness tokens (:mod:`.liveliness`).

May import: only itself (and the root helpers ``cpod_common.command_line``, ``cpod_common.out_folder``).
The lowest wing: ``world`` and ``planning`` read its message types, nothing else of it.
"""
