"""The OpenAPI 3.1 schema of ``vdock serve`` (served at ``/api/openapi.json``).

Written out rather than generated: the tests check that every route the app
serves is here and that the live status validates against ``Status``.
"""

from __future__ import annotations

from vdock import __version__

_NUM = {"type": ["number", "null"]}
_STR = {"type": ["string", "null"]}


def _error(description: str) -> dict:
    return {"description": description,
            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}


def _json(ref: str, description: str) -> dict:
    return {"description": description, "content": {"application/json": {"schema": {"$ref": ref}}}}


_AUTH = {"401": _error("a token is configured and the request has none (or a wrong one)"),
         "403": _error("the request comes from another site's page, or names a Host that is not served")}


def _motion(summary: str, description: str, refusals: dict, limited: bool = True) -> dict:
    responses = {"202" if limited else "200": _json("#/components/schemas/Accepted", "accepted"),
                 "400": _error("the body is not a JSON object with known keys"), **refusals, **_AUTH}
    if limited:
        responses["429"] = _error("too many motion requests (serve.motion_rate_per_s, serve.motion_burst)")
    return {"post": {"summary": summary, "description": description,
                     "requestBody": {"required": False, "content": {"application/json": {
                         "schema": {"$ref": "#/components/schemas/MotionRequest"}}}},
                     "responses": responses}}


_SCHEMAS = {
    "Error": {"type": "object", "required": ["error"], "additionalProperties": False,
              "properties": {"error": {"type": "string"}}},
    "MotionRequest": {"type": "object", "additionalProperties": False,
                      "properties": {"client": {"type": "string", "maxLength": 64,
                                                "description": "who asks; shown in the result"}}},
    "Accepted": {"type": "object", "required": ["accepted"], "additionalProperties": False,
                 "properties": {"accepted": {"enum": ["dock", "undock", "cancel", "stop"]}}},
    "Login": {"type": "object", "required": ["token"], "additionalProperties": False,
              "properties": {"token": {"type": "string"}}},
    "Features": {"type": "object", "required": ["B_f", "u_L", "u_B", "u_R", "dl"], "properties": {
        "B_f": {"type": ["boolean", "null"]}, "u_L": _NUM, "u_B": _NUM, "u_R": _NUM, "dl": _NUM}},
    "Result": {"type": ["object", "null"], "required": ["mission", "outcome", "reason", "detail", "t_s"],
               "properties": {"mission": {"enum": ["dock", "undock"]},
                              "outcome": {"enum": ["docked", "undocked", "failed", "cancelled", "stopped"]},
                              "reason": _STR, "detail": {"type": "string"}, "t_s": {"type": "number"}}},
    "Status": {
        "type": "object",
        "required": ["state", "active", "mission", "docked", "fault", "last_fault", "result", "features",
                     "l_set_px", "servo_deg", "command", "feedback", "timeline", "loop"],
        "properties": {
            "seq": {"type": "integer", "description": "loop cycle number"},
            "t_s": {"type": "number", "description": "loop time since the service started"},
            "state": {"type": "string", "description": "the state machine's state (Blind, Aiming, Adistance, "
                      "Atangent, Around, Parking, Gate, Backout, Reposition), or how the last mission ended "
                      "(Docked, Undocked, Failed, Cancelled, Stopped), or Idle"},
            "active": {"type": "boolean", "description": "a docking or undocking is in progress"},
            "mission": {"enum": ["dock", "undock", None]},
            "docked": {"type": "boolean"},
            "fault": {**_STR, "description": "the current device fault; motion requests get 503 while set"},
            "last_fault": {"type": ["object", "null"], "properties": {"t_s": {"type": "number"},
                                                                      "cause": {"type": "string"}}},
            "result": {"$ref": "#/components/schemas/Result"},
            "features": {"$ref": "#/components/schemas/Features"},
            "l_set_px": {"type": "number"}, "u0_px": {"type": "number"},
            "servo_deg": {**_NUM, "description": "read back from the servo"},
            "command": {"type": "object", "properties": {"v_cm_s": _NUM, "w_rad_s": _NUM, "servo_deg": _NUM}},
            "feedback": {"type": "object", "properties": {"v_cm_s": _NUM, "w_rad_s": _NUM,
                                                          "contact": {"type": "boolean"}}},
            "timeline": {"type": "array", "items": {"type": "object", "required": ["state", "t_s"], "properties": {
                "state": {"type": "string"}, "t_s": {"type": "number"}}}},
            "events": {"type": "array", "items": {"type": "object", "properties": {
                "t_s": {"type": "number"}, "text": {"type": "string"}}}},
            "loop": {"type": "object", "required": ["alive"], "properties": {
                "alive": {"type": "boolean"}, "rate_hz": {"type": "number"}, "cycles": {"type": "integer"},
                "deadline_misses": {"type": "integer"}, "latency_p50_ms": _NUM, "latency_p99_ms": _NUM,
                "last_cycle_age_ms": _NUM, "crash": _STR}},
        },
    },
}


def schema() -> dict:
    fault = {"503": _error("a device is faulted (the reason is given) or the loop is not running")}
    busy = "a docking or undocking is in progress"
    paths = {
        "/api/status": {"get": {"summary": "the latest loop cycle", "description": "Counts as a poll for "
                                "serve.deadman_s.", "responses": {"200": _json("#/components/schemas/Status",
                                                                               "status"), **_AUTH}}},
        "/api/status/stream": {"get": {"summary": "Server-Sent Events: one Status per loop cycle",
                                       "responses": {"200": {"description": "text/event-stream of Status JSON",
                                                             "content": {"text/event-stream": {}}},
                                                     "503": _error("too many stream clients"), **_AUTH}}},
        "/api/camera.mjpg": {"get": {"summary": "the annotated camera, MJPEG at the loop rate",
                                     "responses": {"200": {"description": "multipart/x-mixed-replace JPEG parts",
                                                           "content": {"multipart/x-mixed-replace": {}}},
                                                   "503": _error("too many stream clients"), **_AUTH}}},
        "/api/camera.jpg": {"get": {"summary": "the latest annotated camera frame",
                                    "responses": {"200": {"description": "JPEG", "content": {"image/jpeg": {}}},
                                                  "503": _error("no frame yet"), **_AUTH}}},
        "/api/dock": _motion("start a docking", "Idle until asked; the state machine runs from the state it "
                             "finds.", {"409": _error(f"{busy}, or already docked"), **fault}),
        "/api/undock": _motion("back out of the station to R_g", "Only when docked.",
                               {"409": _error(f"{busy}, or not docked"), **fault}),
        "/api/cancel": _motion("end the docking or undocking", "The base is at zero within one loop period.",
                               {"409": _error("nothing in progress")}),
        "/api/stop": _motion("stop now", "Always accepted, never rate-limited: the base is commanded to zero "
                             "before the answer, any mission ends.", {}, limited=False),
        "/api/session": {"post": {"summary": "log the console in: the token for a session cookie",
                                  "requestBody": {"required": True, "content": {"application/json": {
                                      "schema": {"$ref": "#/components/schemas/Login"}}}},
                                  "responses": {"204": {"description": "logged in (Set-Cookie)"},
                                                "400": _error("no token is configured, or a malformed body"),
                                                "401": _error("wrong token")}}},
        "/api/openapi.json": {"get": {"summary": "this schema", "responses": {
            "200": {"description": "OpenAPI 3.1", "content": {"application/json": {}}}, **_AUTH}}},
    }
    return {"openapi": "3.1.0",
            "info": {"title": "vdock serve", "version": __version__,
                     "description": "Dock, undock, cancel and stop a vdock robot; watch its status and camera."},
            "components": {"schemas": _SCHEMAS,
                           "securitySchemes": {"token": {"type": "http", "scheme": "bearer"},
                                               "session": {"type": "apiKey", "in": "cookie",
                                                           "name": "vdock_session"}}},
            "security": [{"token": []}, {"session": []}, {}],
            "paths": paths}
