"""The receiving pipeline: link -> depacketiser -> playout -> picture -> output.

A display clock ticks at the stream's frame rate. Between ticks, packets are read from
the link (:class:`~firmware_host.link.keeper.LinkKeeper`) and fed to
:class:`vsynth.codec.Depacketiser`; decoded frames go into a
:class:`vsynth.codec.PlayoutBuffer`, sized from the bundle the sender's HELLO announces;
every tick takes one frame out of it (decoded, interpolated, held, decaying to the rest
face), draws it into the wearer's still with the head moving by the frame's pose
(:class:`vsynth.render.head.MovingHead`) and writes the whole frame to the output. The
still is the model file's (:func:`vsynth.model.still.still_of`) until the sender's fresh
still of this session arrives (STILL packets); before the first frame, and while the link
is lost, the still itself is shown. With ``output.overlay`` the state is written on frames
that are not decoded ones. Keyframe requests and still acknowledgements go back over the
link. Every frame is accounted for in :meth:`ReceivePipeline.summary`; the latency from
the camera timestamp carried in each packet to the rendered frame is measured (valid
when sender and receiver share a monotonic clock, i.e. run on one host, as in the tests).
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from firmware_host.daemon.notify import Notifier
from firmware_host.daemon.rolling import Rolling
from firmware_host.link.keeper import LinkKeeper
from firmware_host.receive.sessions import SessionFile
from firmware_host.receive.sink import FrameSink
from firmware_host.recording import StreamRecorder, paused_note
from vsynth.codec import (
    Authenticator,
    Depacketiser,
    FramesEvent,
    LossEvent,
    PlayoutBuffer,
    PlayoutState,
    SessionEvent,
    StatusEvent,
    StillEvent,
    StreamCoding,
    unpack_blob,
)
from vsynth.errors import VsynthError
from vsynth.model.still import Still, decode_still_image, still_of
from vsynth.render import Renderer
from vsynth.render.head import MovingHead

__all__ = ["ReceiveParts", "ReceivePipeline"]

log = logging.getLogger("vsynth.receive")

_MASK = 0xFFFFFFFF
_LOCAL_STATUS_S = 2.0       # seconds a local refusal stays on the overlay
_LABEL = {PlayoutState.LINK_LOST: "LINK LOST", PlayoutState.STARTING: "WAITING FOR SENDER",
          PlayoutState.HELD: "", PlayoutState.DECAYING: "SIGNAL WEAK"}


@dataclass
class ReceiveParts:
    """What a :class:`ReceivePipeline` is assembled from (by
    :func:`firmware_host.receive.daemon.build_pipeline`; tests inject their own).

    Attributes
    ----------
    coding : vsynth.codec.StreamCoding
        Parameters <-> codec coordinates and the codec table; frames are buffered in codec
        coordinates and mapped back to parameters to be rendered and recorded.
    renderer : vsynth.render.Renderer
        Draws faces at the output size (its background is replaced by the still).
    link : LinkKeeper
    output : FrameSink
    notifier : Notifier
    stop : threading.Event
    auth : Authenticator, optional
        Verifies the packets (None: explicitly unauthenticated).
    sessions : SessionFile, optional
        Accepted sessions on record (one-way links).
    recorder : StreamRecorder, optional
        The received parameter stream.
    display : StreamRecorder, optional
        What the display showed, a row a tick (see :meth:`ReceivePipeline._record_tick`).
    """

    coding: StreamCoding
    renderer: Renderer
    link: LinkKeeper
    output: FrameSink
    notifier: Notifier
    stop: threading.Event
    auth: Authenticator | None = None
    sessions: SessionFile | None = None
    recorder: StreamRecorder | None = None
    display: StreamRecorder | None = None


#: Playout states, numbered as the display recording stores them.
STATES = tuple(PlayoutState)


class ReceivePipeline:
    """See the module docstring.

    Parameters
    ----------
    settings : ReceiveSettings
        ``[playout]`` for the playout buffer; ``[output]`` ``fps``, ``overlay`` (the
        display state written on frames that are not decoded ones), ``max_frames`` (0:
        until ``stop``), ``idle_exit`` (seconds in the link-lost state, once frames had
        arrived, before stopping; 0: never).
    parts : ReceiveParts
    """

    def __init__(self, settings, parts: ReceiveParts) -> None:
        out = settings.output
        self.renderer, self.link, self.output = parts.renderer, parts.link, parts.output
        self.coding, self.table = parts.coding, parts.coding.table
        self.notifier, self.stop = parts.notifier, parts.stop
        self.depacketiser = Depacketiser(self.table, auth=parts.auth, sessions=parts.sessions)
        self.model = parts.renderer.model
        self.still = still_of(self.model)
        self.head: MovingHead | None = None
        self._use_still(self.still, parts.renderer)
        self._playout_args = {"fps": out.fps, **asdict(settings.playout)}
        self.playout = self._new_playout()
        self.recorder, self.display = parts.recorder, parts.display
        self.fps, self.overlay = out.fps, out.overlay
        self.max_frames, self.idle_exit = out.max_frames, out.idle_exit
        self._playout_base: dict[str, int] = {}
        self.remote_status = ""
        self.local_status = ""
        self._local_at = 0.0
        self._pending: dict[int, tuple[np.ndarray, int]] = {}
        # bounded for months of running: counts and means over all, percentiles over a ring
        self.latency_ms = Rolling()
        self.transit_ms = Rolling()           # camera timestamp -> packet decoded
        self.stats = {"ticks": 0, "late_ticks": 0, "loss_events": 0, "render_ms": 0.0,
                      "first_index": None, "last_index": None, "frames_received": 0,
                      "playout_resyncs": 0, "render_skipped": 0,
                      "render_errors": 0, "bytes_received": 0, "fresh_stills": 0,
                      "bad_stills": 0, "first_good_tick": None, "bundle": None}
        self.states: collections.deque[str] = collections.deque(maxlen=256)  # the last ticks
        self.ready = False
        self._last_params: np.ndarray | None = None
        self._last_img: np.ndarray | None = None
        self._shown: np.ndarray | None = None
        self.shown_source: tuple[int, int] | None = None

    # ---- the picture ---------------------------------------------------------------------
    def _use_still(self, still: Still | None, renderer: Renderer) -> None:
        """Draw faces into ``still`` from now on (None: on black, as a model without a
        still gives)."""
        if still is None:
            self.renderer, self.head = renderer, None
            return
        self.renderer = Renderer(self.model, renderer.size, still.image)
        self.head = MovingHead(self.renderer, still.params)
        self._last_params = None                # draw the next frame anew

    def _new_playout(self) -> PlayoutBuffer:
        rest = self.table.mean if self.still is None else self.coding.forward(self.still.params)
        return PlayoutBuffer(rest, **self._playout_args)

    def _fresh_still(self, ev: StillEvent) -> None:
        """The sender's still of this session: the picture's background from now on."""
        try:
            blob = unpack_blob(ev.blob, self.model.n_params)
            still = Still(decode_still_image(blob.image, "the sender's still", blob.fmt),
                          blob.params)
        except VsynthError as e:
            self.stats["bad_stills"] += 1
            log.warning("the sender's still is unusable (keeping the old one): %s", e)
            return
        self.stats["fresh_stills"] += 1
        log.info("fresh still of the session: %dx%d, %d bytes", still.image.shape[1],
                 still.image.shape[0], len(ev.blob))
        self.still = still
        self.playout.mean = self.coding.forward(still.params).astype(np.float32)
        self._use_still(still, self.renderer)

    # ---- input ---------------------------------------------------------------------------
    def _events(self, events) -> None:
        for ev in events:
            if isinstance(ev, FramesEvent):
                self._frames(ev)
            elif isinstance(ev, SessionEvent):
                log.info("sender session %016x: %d frames a packet at %g fps", ev.session,
                         ev.bundle, ev.fps)
                self.stats["bundle"] = ev.bundle
                self.playout.configure(ev.bundle)    # a depth that cannot work: exit 78
                self._playout_args["bundle"] = ev.bundle
            elif isinstance(ev, StillEvent):
                self._fresh_still(ev)
            elif isinstance(ev, LossEvent):
                self.stats["loss_events"] += 1
                log.info("frames %d..%d lost on the link", ev.expected, ev.got - 1)
            elif isinstance(ev, StatusEvent):
                self._status(ev)

    def _frames(self, ev: FramesEvent) -> None:
        """Decoded frames: into the playout buffer, the pending ones (for latency) and
        the recording."""
        arrival = time.monotonic()
        late = self.playout.stats["late"]
        self.playout.push(ev.first_index, ev.frames, arrival)
        if self.playout.stats["late"] - late == len(ev.frames):
            self._resync(ev, arrival)
        stamp = ev.timestamp_ms
        if stamp is None:      # no timestamps on the wire: stamp on arrival
            stamp = int(arrival * 1000) & _MASK
        n = len(ev.frames)
        self.stats["frames_received"] += n
        if self.stats["first_index"] is None:
            self.stats["first_index"] = ev.first_index
        self.stats["last_index"] = ev.first_index + n - 1
        if ev.timestamp_ms is not None:
            transit = ((int(arrival * 1000) & _MASK) - stamp) & _MASK
            if transit < 2**31:
                self.transit_ms.append(float(transit))
        for i, f in enumerate(ev.frames):
            self._pending[ev.first_index + i] = (f, stamp)
            if self.recorder is not None:
                self.recorder.add(ev.first_index + i, stamp / 1000.0,
                                  self.coding.inverse(f), True, arrival=arrival)
        while len(self._pending) > 256:
            del self._pending[min(self._pending)]

    def _status(self, ev: StatusEvent) -> None:
        if ev.remote:
            if ev.code != self.remote_status:
                log.warning("sender status: %s %s", ev.code, ev.text)
            self.remote_status = "" if ev.code == "ok" else ev.code
        else:
            log.warning("receiver: %s: %s", ev.code, ev.text)
            self.local_status = "" if ev.code == "ok" else ev.code
            self._local_at = time.monotonic()

    def _resync(self, ev: FramesEvent, arrival: float) -> None:
        """The display ran ahead of the stream during an outage (a sender slower than the
        display rate): every frame that now arrives is "late". Restart the playout buffer
        at the arriving frames rather than showing the link as lost for ever."""
        old = self.playout.stats
        self.playout = self._new_playout()
        for k in ("pushed", "rejected", "late", "dropped", *(s.value for s in PlayoutState)):
            self._playout_base[k] = self._playout_base.get(k, 0) + old[k]
        self.playout.push(ev.first_index, ev.frames, arrival)
        self.stats["playout_resyncs"] += 1
        log.info("playout resynchronised at frame %d", ev.first_index)

    def playout_stats(self) -> dict:
        """The playout buffer's counters, summed over its restarts (:meth:`_resync`)."""
        cur = self.playout.stats
        return {k: cur[k] + self._playout_base.get(k, 0) for k in cur}

    def _pump(self, until: float) -> None:
        """Read the link until the monotonic time ``until``."""
        while True:
            left = until - time.monotonic()
            packets = self.link.recv_from(max(0.0, min(left, 0.02)))
            for p, source in packets:
                self.stats["bytes_received"] += len(p)
                self._events(self.depacketiser.feed_datagram(p, source))
                if source is not None and self.depacketiser.reply_to == source:
                    self.link.set_peer(source)       # only a packet that verified
            for c, to in self.depacketiser.challenges():
                self.link.send_to(c, to)             # answer, but do not adopt, a source
            for r in self.depacketiser.replies():
                self.link.send(r)
            if left <= 0:
                return

    # ---- output --------------------------------------------------------------------------
    def _source(self, params: np.ndarray, state: PlayoutState):
        """Index and camera timestamp of a GOOD frame (matched among the pending ones)."""
        if state != PlayoutState.GOOD:
            return None
        for idx in sorted(self._pending):
            f, ts = self._pending[idx]
            if np.array_equal(f, params):
                for k in [k for k in self._pending if k <= idx]:
                    del self._pending[k]
                return idx, ts
        return None

    def _tick(self, render: bool = True) -> None:
        """One display tick: take a frame from the playout buffer and output it.

        With ``render`` false (the display is behind: a slow renderer on a loaded machine)
        the previous picture is output again, so the playout buffer is still consumed in
        real time and latency does not grow; such ticks are counted in ``render_skipped``.
        """
        params, state = self.playout.pop()
        src = self._source(params, state)
        t0 = time.perf_counter()
        drawn = render or self._last_img is None
        if not drawn:
            img = self._shown
            self.stats["render_skipped"] += 1
            src = None
        else:
            img = self._render(params, state)
            if self.overlay:
                self._label(img, state)
            self._shown = img
        if state == PlayoutState.GOOD and self.stats["first_good_tick"] is None:
            self.stats["first_good_tick"] = self.stats["ticks"]
        if self.display is not None:
            self._record_tick(params, state, drawn)
        self.shown_source = src             # (index, camera ms) of a decoded frame shown
        self.output.write(img)
        self.stats["render_ms"] += 1000 * (time.perf_counter() - t0)
        if src is not None:
            now_ms = int(time.monotonic() * 1000) & _MASK
            lat = (now_ms - src[1]) & _MASK
            if lat < 2**31:
                self.latency_ms.append(float(lat))
        self.stats["ticks"] += 1
        self.states.append(state.value)
        if not self.ready and self.link.up:     # READY once the pipeline really flows
            self.ready = True
            self.notifier.ready("rendering")
        if self.notifier.watchdog_due():
            self.notifier.watchdog()
        if self.stats["ticks"] % max(1, int(self.fps)) == 0:
            pb = self.playout_stats()
            self.notifier.status(f"{state.value}: {self.stats['frames_received']} frames "
                                 f"received, {self.depacketiser.stats['lost_frames']} lost, "
                                 f"{pb['interpolated'] + pb['held'] + pb['decaying']} "
                                 f"concealed" + paused_note(
                                     getattr(self.recorder, "pause", None),
                                     self.output.pause))

    def _record_tick(self, params: np.ndarray, state: PlayoutState, drawn: bool) -> None:
        """One display row: the tick, the frame index it stands for (-1: none; a held
        tick stands for the frame it waits for), its state, whether it was drawn (0: the
        display was behind and showed the last picture again), the fresh stills received
        so far (0: the model's still) and the parameters of the tick."""
        idx = self.playout.index
        self.display.add(self.stats["ticks"], time.monotonic(), self.coding.inverse(params),
                         state == PlayoutState.GOOD, frame=-1 if idx is None else idx,
                         state=STATES.index(state), drawn=bool(drawn),
                         still=self.stats["fresh_stills"])

    def _draw(self, params: np.ndarray) -> np.ndarray:
        p = self.coding.inverse(params)
        return self.head.frame(p) if self.head is not None else self.renderer.frame(p)

    def _render(self, params: np.ndarray, state: PlayoutState) -> np.ndarray:
        """The frame for ``params`` (codec coordinates); the last one again if unchanged;
        the still itself before anything arrived and while the link is lost."""
        if state in (PlayoutState.STARTING, PlayoutState.LINK_LOST) and self.head is not None:
            self._last_params = None
            return self.head.still.copy()
        if self._last_params is not None and np.array_equal(params, self._last_params):
            return self._last_img.copy()      # held: no need to render again
        try:
            img = self._draw(params)
        except Exception:           # never let one bad frame stop the display
            self.stats["render_errors"] += 1
            log.exception("rendering failed; showing the rest face")
            params = self.playout.mean
            img = self._draw(params)
        self._last_params, self._last_img = params, img.copy()
        return img

    def _label_text(self, state: PlayoutState, now: float | None = None) -> str:
        """The overlay for ``state``. A local refusal (e.g. AUTH_FAILED) is shown only
        while it is recent: once nothing more arrives, the link is shown as lost."""
        label = _LABEL.get(state, "")
        if state != PlayoutState.GOOD and self.remote_status:
            label = f"SENDER: {self.remote_status.upper()}"
        now = time.monotonic() if now is None else now
        recent = now - self._local_at <= _LOCAL_STATUS_S
        if self.local_status and recent and state in (PlayoutState.STARTING,
                                                      PlayoutState.LINK_LOST):
            label = self.local_status.upper()
        return label

    def _label(self, img: np.ndarray, state: PlayoutState) -> None:
        label = self._label_text(state)
        if label:
            cv2.putText(img, label, (16, img.shape[0] - 20), cv2.FONT_HERSHEY_SIMPLEX, 0.9,
                        (0, 0, 255), 2, cv2.LINE_AA)

    def run(self) -> None:
        """Render at ``fps`` until ``stop`` (or ``max_frames`` / ``idle_exit``)."""
        period = 1.0 / self.fps
        next_tick = time.monotonic() + period
        lost_since = None
        while not self.stop.is_set():
            self.link.ensure()
            self._pump(next_tick)
            behind = time.monotonic() - next_tick
            due = 1 + min(4, int(max(0.0, behind) // period))
            for k in range(due):
                self._tick(render=k == due - 1)
            now = time.monotonic()
            next_tick += due * period
            if next_tick < now - 2 * period:      # far behind: restart the display clock
                self.stats["late_ticks"] += 1
                next_tick = now + period
            if self.max_frames and self.stats["ticks"] >= self.max_frames:
                break
            if self.idle_exit > 0 and self.stats["frames_received"]:
                if self.states[-1] == PlayoutState.LINK_LOST.value:
                    lost_since = lost_since or now
                    if now - lost_since >= self.idle_exit:
                        log.info("link lost for %.1f s: stopping", now - lost_since)
                        break
                else:
                    lost_since = None

    def summary(self) -> dict:
        """Counters of the receiver, the playout buffer and the latency."""
        s = dict(self.stats)
        s["receiver"] = dict(self.depacketiser.stats)
        s["playout"] = pb = self.playout_stats()
        s["concealed"] = pb["interpolated"] + pb["held"] + pb["decaying"]
        s["lost_frames"] = self.depacketiser.stats["lost_frames"]
        # Frames that arrived but could not be decoded (a delta frame after a loss, before
        # the next keyframe; a corrupt payload; refused before a matching HELLO).
        r = self.depacketiser.stats
        s["undecodable"] = r["undecodable"] + r["refused"]
        s["link"] = dict(self.link.stats)
        s["link_stats"] = self.link.link_stats()
        if self.latency_ms:
            a = self.latency_ms
            s.update(latency_ms_p50=a.percentile(50), latency_ms_p99=a.percentile(99),
                     latency_ms_mean=a.mean, latency_n=a.n)
        if self.transit_ms:
            a = self.transit_ms
            s.update(transit_ms_p50=a.percentile(50), transit_ms_p99=a.percentile(99))
        s["render_ms_per_frame"] = s["render_ms"] / max(1, s["ticks"])
        s["notify"] = dict(self.notifier.sent)
        return s
