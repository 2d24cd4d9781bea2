/* airground's interactive map (Leaflet, inlined into the page; no tiles, works offline).
 *
 * airgroundMap(id, data) draws into the element `id`:
 *   data.segments  [{c: [[lat, lon], ...], a: aeroway, t: hover text}]   class ag-segment
 *   data.holds     [{p: [lat, lon], t: text}]                           class ag-hold
 *   data.stands    [{p: [lat, lon], t: text}]                           class ag-stand
 *   data.routes    [{c: [[[lat, lon], ...], ...], name, colour, dash}]  class ag-route
 *   data.points    [{p: [lat, lon], t: text, colour}]                   class ag-point
 *   data.aircraft  {start_ms, t0, t1, initial, flights: [{id, t: [...], lat: [...], lon: [...]}]}
 *                  a time slider under the map moves one marker per flight (class ag-aircraft);
 *                  the page's #t=SECONDS sets the slider's first position.
 * It records what it drew on the element (data-drawn-*) once done.
 */
function airgroundMap(id, data) {
  "use strict";
  var el = document.getElementById(id);
  var map = L.map(el, {zoomSnap: 0.25, preferCanvas: false});
  map.attributionControl.setPrefix(false);
  map.attributionControl.addAttribution(data.attribution);
  var colours = data.colours;
  var overlays = {};

  function group(name, items, draw) {
    var layer = L.featureGroup();
    items.forEach(function (item) { draw(item).addTo(layer); });
    if (items.length) { layer.addTo(map); overlays[name] = layer; }
    return layer;
  }

  var graph = group("graph", data.segments, function (s) {
    return L.polyline(s.c, {color: colours[s.a] || colours.other,
                            weight: s.a === "runway" ? 7 : 3, opacity: 0.9,
                            className: "ag-segment"}).bindTooltip(s.t, {sticky: true});
  });
  group("stands and gates", data.stands, function (s) {
    return L.circleMarker(s.p, {radius: 3, color: "#555", weight: 1, fillOpacity: 0.6,
                                className: "ag-stand"}).bindTooltip(s.t);
  });
  group("holding positions", data.holds, function (h) {
    return L.circleMarker(h.p, {radius: 5, color: "#b00020", weight: 2, fillOpacity: 0.9,
                                className: "ag-hold"}).bindTooltip(h.t);
  });
  group("routes", data.routes, function (r) {
    return L.polyline(r.c, {color: r.colour, weight: r.w || 5, opacity: 0.85,
                            dashArray: r.dash || null, className: "ag-route"})
      .bindTooltip(r.name, {sticky: true});
  });
  group("endpoints", data.points, function (p) {
    return L.circleMarker(p.p, {radius: 8, color: "#000", weight: 1, fillColor: p.colour,
                                fillOpacity: 1, className: "ag-point"}).bindTooltip(p.t);
  });
  if (graph.getLayers().length) { map.fitBounds(graph.getBounds(), {padding: [8, 8]}); }
  L.control.layers(null, overlays, {collapsed: true}).addTo(map);
  L.control.scale({imperial: false}).addTo(map);
  if (data.aircraft) { slider(el, map, data.aircraft); }
  el.setAttribute("data-drawn-segments", String(graph.getLayers().length));
  el.setAttribute("data-drawn-routes", String(data.routes.length));
  el.setAttribute("data-drawn-holds", String(data.holds.length));
  el.setAttribute("data-ready", "yes");
}

function slider(el, map, air) {
  "use strict";
  var box = document.createElement("div");
  box.className = "ag-time";
  var play = document.createElement("button");
  play.type = "button";
  play.textContent = "play";
  var input = document.createElement("input");
  input.type = "range";
  input.min = String(air.t0);
  input.max = String(air.t1);
  input.step = "1";
  input.className = "ag-slider";
  var label = document.createElement("span");
  box.appendChild(play);
  box.appendChild(input);
  box.appendChild(label);
  el.parentNode.insertBefore(box, el.nextSibling);
  var markers = air.flights.map(function (f) {
    return L.circleMarker([f.lat[0], f.lon[0]], {radius: 7, color: "#fff", weight: 2,
                                                 fillColor: "#1f5fbf", fillOpacity: 1,
                                                 className: "ag-aircraft"})
      .bindTooltip(f.id, {permanent: false});
  });

  function where(f, t) {
    var n = f.t.length;
    if (t < f.t[0] || t > f.t[n - 1]) { return null; }
    var lo = 0, hi = n - 1;
    while (hi - lo > 1) {
      var mid = (lo + hi) >> 1;
      if (f.t[mid] <= t) { lo = mid; } else { hi = mid; }
    }
    var span = f.t[hi] - f.t[lo], w = span > 0 ? (t - f.t[lo]) / span : 0;
    return [f.lat[lo] + w * (f.lat[hi] - f.lat[lo]), f.lon[lo] + w * (f.lon[hi] - f.lon[lo])];
  }

  function show(t) {
    var shown = 0;
    air.flights.forEach(function (f, i) {
      var p = where(f, t);
      if (p === null) { map.removeLayer(markers[i]); return; }
      markers[i].setLatLng(p).addTo(map);
      shown += 1;
    });
    var stamp = new Date(air.start_ms + 1000 * t).toISOString().slice(11, 19);
    label.textContent = " " + stamp + " UTC (t = " + Math.round(t) + " s), " + shown +
      " aircraft moving";
    el.setAttribute("data-aircraft-shown", String(shown));
    el.setAttribute("data-time", String(t));
  }

  var hash = /[#&]t=([0-9.]+)/.exec(window.location.hash);
  input.value = String(hash ? Number(hash[1]) : air.initial);
  show(Number(input.value));
  input.addEventListener("input", function () { show(Number(input.value)); });
  var timer = null;
  play.addEventListener("click", function () {
    if (timer) { clearInterval(timer); timer = null; play.textContent = "play"; return; }
    play.textContent = "pause";
    timer = setInterval(function () {
      var t = Number(input.value) + Math.max(1, (air.t1 - air.t0) / 300);
      if (t > air.t1) { t = air.t0; }
      input.value = String(t);
      show(t);
    }, 50);
  });
}
