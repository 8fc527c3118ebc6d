/**
 * Live streams over WebSocket (``/api/runs/{id}/live``, ``/api/experiments/{id}/live``), with
 * reconnects and a state the page shows.
 *
 * The server sends ``hello`` first, then ``batch``es of messages. On every hello (the first one
 * and after each reconnect) the page refetches what it shows, since points may have been missed
 * while the socket was down; a message with ``dropped`` (this browser fell behind and the
 * server skipped messages) asks for the same. Reconnects back off from 0.5 s to 15 s.
 */

import type { ExperimentOut, RunOut } from "./api/client.ts";
import type { LivePoint } from "./data/series.ts";

export type ConnectionState = "connecting" | "live" | "reconnecting" | "offline" | "closed";

export type LiveMessage =
  | { type: "points"; run_id: number; points: LivePoint[]; episodes_done: number; dropped?: number }
  | { type: "frames"; run_id: number; episode: number; frames: unknown[]; dropped?: number }
  | { type: "status"; run: RunOut; dropped?: number };

export type Hello = { type: "hello"; run?: RunOut; experiment?: ExperimentOut };

export interface LiveHandlers {
  hello(hello: Hello): void;
  /** ``receivedAt`` is performance.now() when the batch arrived (for latency figures). */
  messages(messages: LiveMessage[], receivedAt: number): void;
  state(state: ConnectionState, detail: string): void;
}

const MIN_DELAY_MS = 500;
const MAX_DELAY_MS = 15_000;
const PING_MS = 20_000;

export class LiveStream {
  private socket: WebSocket | null = null;
  private delay = MIN_DELAY_MS;
  private timer: number | undefined;
  private ping: number | undefined;
  private closed = false;
  attempts = 0;

  constructor(
    private readonly path: string,
    private readonly token: string,
    private readonly handlers: LiveHandlers,
  ) {
    this.connect();
  }

  private connect(): void {
    if (this.closed) return;
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const address = `${scheme}://${location.host}${this.path}?token=${encodeURIComponent(this.token)}`;
    this.handlers.state(this.attempts ? "reconnecting" : "connecting", "");
    this.attempts++;
    let socket: WebSocket;
    try {
      socket = new WebSocket(address);
    } catch (error) {
      this.retry(String(error));
      return;
    }
    this.socket = socket;
    socket.onmessage = (event: MessageEvent<string>) => {
      const receivedAt = performance.now();
      let data: { type?: string; messages?: LiveMessage[] };
      try {
        data = JSON.parse(event.data) as typeof data;
      } catch {
        return;
      }
      if (data.type === "hello") {
        this.delay = MIN_DELAY_MS;
        this.handlers.state("live", "");
        this.handlers.hello(data as Hello);
      } else if (data.type === "batch" && Array.isArray(data.messages)) {
        this.handlers.messages(data.messages, receivedAt);
      }
    };
    socket.onclose = (event: CloseEvent) => {
      window.clearInterval(this.ping);
      if (this.socket !== socket) return;
      this.socket = null;
      if (this.closed) return;
      if (event.code === 4401 || event.code === 4404 || event.code === 4403) {
        this.handlers.state("closed", event.reason || "refused by the server");
        return;
      }
      this.retry(event.reason || `closed (${event.code})`);
    };
    this.ping = window.setInterval(() => {
      if (socket.readyState === WebSocket.OPEN) socket.send("ping");
    }, PING_MS);
  }

  private retry(reason: string): void {
    const wait = this.delay * (0.75 + Math.random() * 0.5);
    this.delay = Math.min(this.delay * 2, MAX_DELAY_MS);
    this.handlers.state(navigator.onLine === false ? "offline" : "reconnecting", `${reason}; retrying in ${(wait / 1000).toFixed(1)} s`);
    this.timer = window.setTimeout(() => this.connect(), wait);
  }

  close(): void {
    this.closed = true;
    window.clearTimeout(this.timer);
    window.clearInterval(this.ping);
    const socket = this.socket;
    this.socket = null;
    socket?.close();
  }
}

/** Resolves after the next frame has been presented: the "on screen" instant of a draw. */
export function afterPaint(): Promise<number> {
  return new Promise((resolve) =>
    requestAnimationFrame(() => requestAnimationFrame(() => resolve(performance.now()))),
  );
}
