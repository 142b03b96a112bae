// Live updates of the server-rendered pages: every element with data-live="URL" is
// refreshed from that URL (the same page with ?fragment=...).  Without JavaScript the
// pages still work; they only stop updating by themselves.
"use strict";
(function () {
  var EVERY = 2000;

  function get(url) {
    return fetch(url, {credentials: "same-origin", headers: {"Accept": "text/html"}, cache: "no-store"})
      .then(function (r) { if (!r.ok) { throw new Error("HTTP " + r.status); } return r.text(); });
  }

  function bump(el) {
    el.setAttribute("data-live-updates", String(Number(el.getAttribute("data-live-updates") || 0) + 1));
  }

  // On a sweep page: when the result count changes, refresh the analysis and the figures
  // (at most every RESULTS_EVERY ms while the sweep runs: each new count is a new analysis
  // and new figures on the server); stop once the sweep is over and its results are shown,
  // and not while the analysis is still being computed (data-pending, asked every EVERY ms).
  // Returns a promise of "go on".
  var RESULTS_EVERY = 30000;
  var resultsAt = Date.now();
  function afterSweepLive(el) {
    var body = el.querySelector("[data-n]");
    var results = document.getElementById("results");
    if (!body) { return Promise.resolve(true); }
    var more = body.getAttribute("data-final") !== "1";
    var pending = results && results.querySelector("[data-pending]") !== null;
    var due = results && (!more || pending || Date.now() - resultsAt >= RESULTS_EVERY || results.getAttribute("data-n") === "0");
    if (due && (pending || results.getAttribute("data-n") !== body.getAttribute("data-n"))) {
      resultsAt = Date.now();
      var n = body.getAttribute("data-n");
      return get(results.getAttribute("data-url")).then(function (html) {
        results.innerHTML = html;
        results.setAttribute("data-n", n);
        bump(results);
        return more || results.querySelector("[data-pending]") !== null;
      });
    }
    return Promise.resolve(more);
  }

  function poll(el) {
    var url = el.getAttribute("data-live");
    var after = el.id === "live" ? afterSweepLive : function () { return Promise.resolve(true); };
    var wait = EVERY;
    function tick() {
      if (document.hidden) { setTimeout(tick, EVERY); return; }
      get(url).then(function (html) {
        el.innerHTML = html;
        bump(el);
        wait = EVERY;
        return after(el);
      }).then(function (more) {
        if (more) { setTimeout(tick, wait); } else { el.setAttribute("data-live-done", "1"); }
      }).catch(function () {
        wait = Math.min(wait * 2, 30000);
        setTimeout(tick, wait);
      });
    }
    setTimeout(tick, EVERY);
  }

  // A sweep's figure (img[data-figure]) is drawn by a worker: until it is there its URL
  // answers 503 with Retry-After, and the image asks again after that many seconds (at most
  // FIGURE_TRIES times); any other answer (404, 413, 500: a reason in text) ends it.  Error
  // events do not bubble: they are caught on the way down, and start() looks at the images
  // that failed before this script ran.
  var FIGURE_TRIES = 300;
  function retryFigure(img) {
    var tries = Number(img.getAttribute("data-tries") || 0) + 1;
    if (tries > FIGURE_TRIES) { return; }
    img.setAttribute("data-tries", String(tries));
    fetch(img.src, {credentials: "same-origin", cache: "no-store"}).then(function (r) {
      if (r.status !== 503) { img.setAttribute("data-failed", String(r.status)); return; }
      var wait = 1000 * Number(r.headers.get("Retry-After") || 2);
      setTimeout(function () {
        var u = new URL(img.src, document.baseURI);
        u.searchParams.set("try", String(tries));
        img.src = u.toString();
      }, wait);
    }).catch(function () { setTimeout(function () { retryFigure(img); }, 5000); });
  }
  document.addEventListener("error", function (ev) {
    var img = ev.target;
    if (img && img.tagName === "IMG" && img.hasAttribute("data-figure")) { retryFigure(img); }
  }, true);

  function start() {
    var els = document.querySelectorAll("[data-live]");
    for (var i = 0; i < els.length; i++) { poll(els[i]); }
    var imgs = document.querySelectorAll("img[data-figure]");
    for (var k = 0; k < imgs.length; k++) {
      if (imgs[k].complete && imgs[k].naturalWidth === 0 && !imgs[k].hasAttribute("data-tries")) { retryFigure(imgs[k]); }
    }
  }
  if (document.readyState === "loading") {
    document.addEventListener("DOMContentLoaded", start);
  } else {
    start();
  }
})();
