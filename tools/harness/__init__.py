"""Helpers shared by the tests and the benchmarks (not installed with the package).

``attack``  a hostile peer against a running receiver over UDP (forgeries, replays, a
            sender restarted with its clock behind)
``soak``    a track through packetiser -> any link pair -> depacketiser -> playout buffer,
            every decoded frame compared bit for bit
``synthetic`` smooth synthetic parameter trajectories
``ptyline`` a real serial line: two ptys joined by a relay paced at a baud rate
``udpproxy`` an impaired UDP link (random loss, an outage window) between two ends
"""
