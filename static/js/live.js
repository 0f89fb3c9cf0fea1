// The live pose stream (WS /ws/poses?run=ID) with reconnection: exponential backoff with jitter,
// 0.5 s doubling to 10 s. `onOpen(reconnected)` lets the page refetch history after a gap.

export class LiveSocket {
  /**
   * @param {object} handlers
   * @param {(msg: object) => void} handlers.onMessage
   * @param {(state: string) => void} [handlers.onState]  idle | connecting | open | reconnecting
   * @param {(reconnected: boolean) => void} [handlers.onOpen]
   */
  constructor({ onMessage, onState = () => {}, onOpen = () => {} }) {
    this.onMessage = onMessage;
    this.onState = onState;
    this.onOpen = onOpen;
    this.runId = null;
    this.ws = null;
    this.attempt = 0;
    this.timer = null;
    this.everOpened = false;
  }

  url(runId) {
    const scheme = location.protocol === "https:" ? "wss:" : "ws:";
    return `${scheme}//${location.host}/ws/poses?run=${encodeURIComponent(runId)}`;
  }

  follow(runId) {
    if (runId === this.runId && (this.ws || this.timer)) return;
    this.close();
    this.runId = runId;
    this.attempt = 0;
    this.everOpened = false;
    if (runId !== null) this._connect();
  }

  close() {
    clearTimeout(this.timer);
    this.timer = null;
    const ws = this.ws;
    this.ws = null;
    this.runId = null;
    if (ws) {
      ws.onclose = ws.onerror = ws.onmessage = ws.onopen = null;
      try { ws.close(); } catch { /* already closed */ }
    }
    this.onState("idle");
  }

  _connect() {
    const runId = this.runId;
    this.onState(this.everOpened || this.attempt ? "reconnecting" : "connecting");
    let ws;
    try {
      ws = new WebSocket(this.url(runId));
    } catch {
      this._retry();
      return;
    }
    this.ws = ws;
    ws.onopen = () => {
      const reconnected = this.everOpened || this.attempt > 0;
      this.everOpened = true;
      this.attempt = 0;
      this.onState("open");
      this.onOpen(reconnected);
    };
    ws.onmessage = (event) => {
      let msg;
      try { msg = JSON.parse(event.data); } catch { return; }
      this.onMessage(msg);
    };
    ws.onclose = () => {
      if (this.ws !== ws) return;
      this.ws = null;
      this._retry();
    };
    ws.onerror = () => { /* onclose follows */ };
  }

  _retry() {
    if (this.runId === null) return;
    this.onState("reconnecting");
    const delay = Math.min(10000, 500 * 2 ** this.attempt) * (0.75 + 0.5 * Math.random());
    this.attempt = Math.min(this.attempt + 1, 10);
    clearTimeout(this.timer);
    this.timer = setTimeout(() => this._connect(), delay);
  }
}
