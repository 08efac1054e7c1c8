"""``vdock serve``: the docking service, its HTTP JSON API and the browser console.

- :mod:`vdock.serve.service`: owns the devices and the idle real-time loop on its own thread,
  and decides what a client may ask (409 busy or not docked, 503 faulted);
- :mod:`vdock.serve.security`: bind address, token, same-origin and rate-limit rules;
- :mod:`vdock.serve.hub`: fans each loop cycle out to the status and camera streams;
- :mod:`vdock.serve.app`: the aiohttp application and the server thread;
- :mod:`vdock.serve.openapi`: the API's OpenAPI 3.1 schema;
- ``static/``: the console (plain HTML, CSS and JavaScript, nothing fetched from elsewhere).
"""
