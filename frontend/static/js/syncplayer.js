// SyncPlayer: two <video> elements that play, pause, seek, restart and change speed together.
//
// The longer clip is the clock. The shorter one follows it: small drift is absorbed by nudging its
// playbackRate, large drift by a seek, and once the clock passes its end it holds its last frame.
// Looping is done here, not with the `loop` attribute, so that both clips wrap at the same moment.
"use strict";

class SyncPlayer {
  constructor(left, right, { fps = 30, onTick = () => {}, onPlayedThrough = () => {} } = {}) {
    this.videos = [left, right];
    this.fps = fps;
    this.speed = 1;
    this.loop = true;
    this.playing = false;
    this.onTick = onTick;
    this.onPlayedThrough = onPlayedThrough;
    this.playedThrough = [false, false];
    this._raf = null;
    for (const v of this.videos) {
      v.loop = false;
      v.muted = true;
      v.playsInline = true;
      v.addEventListener("ended", () => this._onEnded(v));
    }
  }

  get frame() { return 1 / this.fps; }

  get duration() {
    return Math.max(...this.videos.map((v) => (Number.isFinite(v.duration) ? v.duration : 0)));
  }

  get master() {
    const [a, b] = this.videos;
    return (b.duration || 0) > (a.duration || 0) ? b : a;
  }

  get follower() { return this.master === this.videos[0] ? this.videos[1] : this.videos[0]; }

  get currentTime() { return this.master.currentTime; }

  load(leftUrl, rightUrl, fps = 30) {
    this.stop();
    this.fps = fps;
    this.playedThrough = [false, false];
    const ready = this.videos.map((v, i) => new Promise((resolve, reject) => {
      const url = i === 0 ? leftUrl : rightUrl;
      if (!url) { reject(new Error("this pair has no video yet")); return; }
      const ok = () => { cleanup(); resolve(); };
      const bad = () => { cleanup(); reject(new Error(`video failed to load: ${url}`)); };
      const cleanup = () => { v.removeEventListener("canplaythrough", ok); v.removeEventListener("error", bad); };
      v.addEventListener("canplaythrough", ok);
      v.addEventListener("error", bad);
      v.src = url;
      v.load();
    }));
    return Promise.all(ready).then(() => { for (const v of this.videos) v.playbackRate = this.speed; });
  }

  async play() {
    if (this.playing) return;
    if (this.master.ended || this.master.currentTime >= this.duration - this.frame / 2) this._seekBoth(0);
    this.playing = true;
    const follower = this.follower;
    const starts = [this.master.play()];
    if (follower.currentTime < follower.duration - this.frame / 2) starts.push(follower.play());
    await Promise.allSettled(starts);
    this._tick();
  }

  pause() {
    this.playing = false;
    for (const v of this.videos) v.pause();
    if (this._raf) cancelAnimationFrame(this._raf);
    this._raf = null;
    this._align();
    this.onTick(this);
  }

  stop() {
    this.pause();
    for (const v of this.videos) v.removeAttribute("src");
  }

  toggle() { return this.playing ? this.pause() : this.play(); }

  seek(seconds) {
    this._seekBoth(Math.max(0, Math.min(seconds, this.duration)));
    this.onTick(this);
  }

  restart() {
    this._seekBoth(0);
    this.play();
  }

  setSpeed(rate) {
    this.speed = rate;
    for (const v of this.videos) v.playbackRate = rate;
    this._align();
  }

  // Seconds between the two clips' positions, clipped to the shorter clip's length.
  drift() {
    const target = Math.min(this.master.currentTime, this.follower.duration);
    return Math.abs(this.follower.currentTime - target);
  }

  _seekBoth(seconds) {
    for (const v of this.videos) v.currentTime = Math.min(seconds, v.duration || 0);
  }

  _align() {
    const f = this.follower;
    f.currentTime = Math.min(this.master.currentTime, f.duration || 0);
    f.playbackRate = this.speed;
  }

  _markPlayed(video) {
    const i = this.videos.indexOf(video);
    if (!this.playedThrough[i]) {
      this.playedThrough[i] = true;
      this.onPlayedThrough(this.playedThrough.slice());
    }
  }

  _onEnded(video) {
    this._markPlayed(video);
    if (video !== this.master) return;
    this._markPlayed(this.follower);
    if (this.playing && this.loop) {
      this._seekBoth(0);
      for (const v of this.videos) v.play();
    } else {
      this.playing = false;
    }
  }

  _tick() {
    if (!this.playing) return;
    const m = this.master;
    const f = this.follower;
    const target = m.currentTime;
    if (target >= f.duration - this.frame / 2) {
      this._markPlayed(f);
      if (!f.paused) f.pause();
    } else {
      if (f.paused && !m.paused) { f.currentTime = target; f.play(); }
      const d = f.currentTime - target;
      if (Math.abs(d) > 0.25) {
        f.currentTime = target;
      } else if (Math.abs(d) > this.frame / 4) {
        f.playbackRate = this.speed * (1 - Math.max(-0.25, Math.min(0.25, d * 3)));
      } else if (f.playbackRate !== this.speed) {
        f.playbackRate = this.speed;
      }
    }
    this.onTick(this);
    this._raf = requestAnimationFrame(() => this._tick());
  }
}

window.SyncPlayer = SyncPlayer;
