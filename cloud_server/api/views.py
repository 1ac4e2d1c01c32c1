"""REST API v1. Views parse input, call one service or selector, and shape the output."""

from __future__ import annotations

import re

from django.http import FileResponse
from django.shortcuts import get_object_or_404
from django.utils.decorators import method_decorator
from django.views.decorators.http import condition
from drf_spectacular.types import OpenApiTypes
from drf_spectacular.utils import OpenApiParameter, OpenApiResponse, extend_schema
from rest_framework import generics, status
from rest_framework.authentication import BasicAuthentication, SessionAuthentication
from rest_framework.exceptions import APIException, NotFound, ValidationError
from rest_framework.parsers import JSONParser, MultiPartParser
from rest_framework.permissions import AllowAny
from rest_framework.response import Response
from rest_framework.views import APIView

from cloud_server.api.health import health_check
from cloud_server.api.permissions import IsRobot, IsRobotOrStaff, IsStaff, robot_of
from cloud_server.api.serializers import (
    ErrorSerializer,
    GuideDetailSerializer,
    HealthSerializer,
    RobotCreatedSerializer,
    RobotSerializer,
    RoundCreateSerializer,
    RoundDetailSerializer,
    RoundSerializer,
    StaffTokenSerializer,
    TokenSerializer,
    UploadCreateSerializer,
    UploadSerializer,
)
from cloud_server.api.staff_auth import STAFF_TOKEN_MAX_AGE_S, staff_token_issue
from cloud_server.api.throttling import RoundThrottle, UploadThrottle
from cloud_server.federation.models import FusionRound, Upload
from cloud_server.federation.rounds import round_rerun, round_start
from cloud_server.federation.services import upload_create
from cloud_server.guides.models import Guide
from cloud_server.guides.selectors import guide_for_round, guide_latest_for_sensor
from cloud_server.robots.models import SENSOR_CHOICES, Robot
from cloud_server.robots.services import robot_create, token_issue, token_revoke
from fil.strict_json import StrictJsonError, strict_loads

METRICS_MAX_BYTES = 16 * 1024  # 50 short names and numbers fit in a few kB
FEATURE_STATS_MAX_BYTES = 64 * 1024  # two vectors of at most 1024 numbers (256 in the widest layer)
IDEMPOTENCY_KEY = re.compile(r"[\x21-\x7e]{1,200}")  # the Upload field holds 200 characters

SENSORS = [c for c, _ in SENSOR_CHOICES]


def _errors(*codes: int) -> dict[int, OpenApiResponse]:
    return {c: OpenApiResponse(ErrorSerializer, description="error body (see 'code')") for c in codes}


class UploadListCreate(generics.ListAPIView):
    """Robots upload the parameters of their private policies; robots list their own, staff all."""

    serializer_class = UploadSerializer
    permission_classes = [IsRobotOrStaff]
    throttle_classes = [UploadThrottle]
    parser_classes = [MultiPartParser]

    def get_queryset(self):
        qs = Upload.objects.select_related("robot").prefetch_related("rounds")
        robot = robot_of(self.request)
        return qs.filter(robot=robot) if robot else qs

    @extend_schema(
        request={"multipart/form-data": UploadCreateSerializer},
        parameters=[OpenApiParameter("Idempotency-Key", str, OpenApiParameter.HEADER, description="safe retries")],
        responses={201: UploadSerializer, 200: UploadSerializer, **_errors(400, 401, 403, 409, 413, 415)},
        description="Upload a model in the fil wire format. The file passes the strict decoder before anything "
        "is stored. A retry with the same Idempotency-Key and the same file gives the same response and no new "
        "row; the same key with another file is a 409.",
    )
    def post(self, request, *args, **kwargs):
        robot = robot_of(request)
        if robot is None:
            self.permission_denied(request, message=IsRobot.message)
        _check_body_framing(request)
        form = UploadCreateSerializer(data=request.data)
        form.is_valid(raise_exception=True)
        metrics = form.validated_data.get("metrics")
        if metrics is not None:
            try:  # bounded and strict: no duplicate names, NaN, huge numbers, lone surrogates or deep nesting
                metrics = strict_loads(metrics, max_bytes=METRICS_MAX_BYTES, max_depth=2)
            except StrictJsonError as e:
                raise ValidationError({"metrics": f"not valid JSON: {e}"}) from None
        feature_stats = form.validated_data.get("feature_stats")
        if feature_stats is not None:
            try:
                feature_stats = strict_loads(feature_stats, max_bytes=FEATURE_STATS_MAX_BYTES, max_depth=2)
            except StrictJsonError as e:
                raise ValidationError({"feature_stats": f"not valid JSON: {e}"}) from None
        key = request.headers.get("Idempotency-Key")
        if key is not None and not IDEMPOTENCY_KEY.fullmatch(key):
            raise ValidationError(
                {"Idempotency-Key": "must be 1 to 200 printable ASCII characters (a UUID is a good choice)"}
            )
        upload, replayed = upload_create(
            robot=robot,
            data=form.validated_data["file"].read(),
            sensor=form.validated_data["sensor"],
            preset=form.validated_data["preset"],
            metrics=metrics,
            idempotency_key=key,
            feature_stats=feature_stats,
        )
        body = UploadSerializer(upload).data
        headers = {"Idempotent-Replayed": "true"} if replayed else {}
        return Response(body, status=status.HTTP_201_CREATED, headers=headers)


class LengthRequired(APIException):
    status_code = 411
    default_code = "length_required"


class UnsupportedEncoding(APIException):
    status_code = 415
    default_code = "unsupported_content_encoding"


def _check_body_framing(request) -> None:
    """Say what is wrong with a body Django cannot read as a form, before the form parser guesses."""
    encoding = request.headers.get("Content-Encoding", "identity").strip().lower()
    if encoding not in ("", "identity"):
        raise UnsupportedEncoding("Content-Encoding is not accepted on uploads: send the multipart body as it is")
    length = request.META.get("CONTENT_LENGTH") or ""
    if not length.isdigit() or int(length) == 0:
        raise LengthRequired("an upload needs a Content-Length header (a chunked body without one cannot be read here)")


class UploadDetail(generics.RetrieveAPIView):
    serializer_class = UploadSerializer
    permission_classes = [IsRobotOrStaff]

    def get_queryset(self):
        robot = robot_of(self.request)
        qs = Upload.objects.select_related("robot")
        return qs.filter(robot=robot) if robot else qs


class RoundListCreate(generics.ListAPIView):
    serializer_class = RoundSerializer
    permission_classes = [IsRobotOrStaff]
    throttle_classes = [RoundThrottle]
    parser_classes = [JSONParser]
    queryset = FusionRound.objects.prefetch_related("guides")

    @extend_schema(
        request=RoundCreateSerializer,
        responses={201: RoundDetailSerializer, **_errors(400, 401, 403, 409)},
        description="Staff: start an offline fusion round (defaults from the server's settings).",
    )
    def post(self, request, *args, **kwargs):
        if not IsStaff().has_permission(request, self):
            self.permission_denied(request, message=IsStaff.message)
        form = RoundCreateSerializer(data=request.data)
        form.is_valid(raise_exception=True)
        d = form.validated_data
        r = round_start(
            mode=d["mode"],
            rule=d.get("rule"),
            l2=d.get("l2"),
            epochs=d.get("epochs"),
            preset=d.get("preset"),
            sensor_presets=d.get("sensor_presets"),
            sensors=d.get("sensors"),
            upload_ids=d.get("uploads"),
            requested_by=request.user.get_username(),
        )
        return Response(RoundDetailSerializer(r, context={"request": request}).data, status=status.HTTP_201_CREATED)


class RoundDetail(generics.RetrieveAPIView):
    serializer_class = RoundDetailSerializer
    permission_classes = [IsRobotOrStaff]
    throttle_classes = [RoundThrottle]
    queryset = FusionRound.objects.prefetch_related("guides")


class RoundRerun(APIView):
    permission_classes = [IsStaff]

    @extend_schema(request=None, responses={202: RoundDetailSerializer, **_errors(401, 403, 404, 409)})
    def post(self, request, pk: int):
        get_object_or_404(FusionRound, pk=pk)
        body = RoundDetailSerializer(round_rerun(pk), context={"request": request}).data
        return Response(body, status=status.HTTP_202_ACCEPTED)


def _sensor_or_404(sensor: str) -> None:
    if sensor not in SENSORS:
        raise NotFound(f"unknown sensor {sensor!r}; valid: {', '.join(SENSORS)}")


def _guide(sensor: str, round_id: int | None) -> Guide:
    _sensor_or_404(sensor)
    guide = guide_for_round(round_id, sensor) if round_id else guide_latest_for_sensor(sensor)
    if guide is None:
        where = f"in round {round_id}" if round_id else "yet"
        raise NotFound(f"no {sensor} guide published {where}; run again after a fusion round")
    return guide


class GuidePruned(APIException):
    status_code = status.HTTP_410_GONE
    default_code = "guide_pruned"


def _weights_of(guide: Guide) -> Guide:
    """The guide, when its file is still kept; 410 naming what to fetch instead when retention pruned it."""
    if guide.pruned_at is not None or not guide.file:
        raise GuidePruned(
            f"the {guide.sensor} guide of round {guide.round_id} was pruned by the cloud's retention "
            f"(FIL_RETAIN_GUIDES keeps each sensor's newest guides); GET guides/{guide.sensor}/ for the newest"
        )
    return guide


class GuideLatest(APIView):
    permission_classes = [IsRobotOrStaff]

    @extend_schema(responses={200: GuideDetailSerializer, **_errors(401, 404)})
    def get(self, request, sensor: str, round_id: int | None = None):
        return Response(GuideDetailSerializer(_guide(sensor, round_id)).data)


def _weights_etag(request, sensor: str, round_id: int | None = None) -> str:
    """The guide weights' ETag: their sha256 (Django's ``condition`` quotes it and answers If-None-Match)."""
    return _weights_of(_guide(sensor, round_id)).sha256


class GuideWeights(APIView):
    permission_classes = [IsRobotOrStaff]

    @extend_schema(
        responses={(200, "application/octet-stream"): OpenApiTypes.BINARY, 304: None, **_errors(401, 404, 410)},
        description="The guide's weights (fil wire format). ETag is the sha256; If-None-Match gives 304.",
    )
    @method_decorator(condition(etag_func=_weights_etag))
    def get(self, request, sensor: str, round_id: int | None = None):
        guide = _weights_of(_guide(sensor, round_id))
        resp = FileResponse(guide.file.open("rb"), content_type="application/octet-stream")
        resp["Content-Disposition"] = f'attachment; filename="guide-{sensor}-round{guide.round_id}.safetensors"'
        resp["X-Fil-Sha256"] = guide.sha256
        resp["X-Fil-Round"] = str(guide.round_id)
        return resp


class RobotMe(APIView):
    permission_classes = [IsRobot]

    @extend_schema(responses={200: RobotSerializer, **_errors(401, 403)})
    def get(self, request):
        return Response(RobotSerializer(robot_of(request)).data)


class RobotListCreate(generics.ListAPIView):
    serializer_class = RobotSerializer
    permission_classes = [IsStaff]
    parser_classes = [JSONParser]
    queryset = Robot.objects.all()

    @extend_schema(request=RobotSerializer, responses={201: RobotCreatedSerializer, **_errors(400, 401, 403)})
    def post(self, request):
        form = RobotSerializer(data=request.data)
        form.is_valid(raise_exception=True)
        robot, token = robot_create(
            name=form.validated_data["name"], sensor=form.validated_data["sensor"], owner=request.user
        )
        return Response({**RobotSerializer(robot).data, "token": token}, status=status.HTTP_201_CREATED)


class RobotDetail(generics.RetrieveUpdateAPIView):
    serializer_class = RobotSerializer
    permission_classes = [IsStaff]
    parser_classes = [JSONParser]
    queryset = Robot.objects.all()
    http_method_names = ["get", "patch"]


class RobotToken(APIView):
    permission_classes = [IsStaff]

    @extend_schema(
        request=None,
        responses={201: TokenSerializer, **_errors(401, 403, 404)},
        description="Revoke the robot's tokens and issue a new one (shown once).",
    )
    def post(self, request, pk: int):
        robot = get_object_or_404(Robot, pk=pk)
        token_revoke(robot=robot)
        return Response({"token": token_issue(robot=robot)}, status=status.HTTP_201_CREATED)

    @extend_schema(request=None, responses={204: None, **_errors(401, 403, 404)})
    def delete(self, request, pk: int):
        token_revoke(robot=get_object_or_404(Robot, pk=pk))
        return Response(status=status.HTTP_204_NO_CONTENT)


class StaffToken(APIView):
    """A staff user's password, checked once, for a signed token that expires (cloud_server.api.staff_auth):
    what a polling script sends instead of HTTP Basic, whose password check costs about a second of CPU."""

    permission_classes = [IsStaff]
    authentication_classes = [BasicAuthentication, SessionAuthentication]  # a token cannot renew itself

    @extend_schema(
        request=None,
        responses={201: StaffTokenSerializer, **_errors(401, 403)},
        description="A staff token for 'Authorization: Staff <token>', valid expires_in_s seconds.",
    )
    def post(self, request):
        body = {"token": staff_token_issue(request.user), "expires_in_s": STAFF_TOKEN_MAX_AGE_S}
        return Response(body, status=status.HTTP_201_CREATED)


class Health(APIView):
    """Without staff credentials: ok or not per component and nothing else (no vendor, transport or host
    name); staff (session, Basic or a staff token) see the details. Bad credentials are not an error here."""

    permission_classes = [AllowAny]

    def perform_authentication(self, request) -> None:  # authenticate lazily, and never refuse
        pass

    @staticmethod
    def _is_staff(request) -> bool:
        try:
            return bool(getattr(request.user, "is_staff", False))
        except APIException:
            return False

    @extend_schema(
        parameters=[
            OpenApiParameter(
                "scope",
                str,
                enum=["all", "web"],
                description="web: only this process and "
                "its database (a container liveness check); all: database, broker, worker",
            )
        ],
        responses={200: HealthSerializer, 503: HealthSerializer},
    )
    def get(self, request):
        body = health_check(web_only=request.query_params.get("scope") == "web")
        code = 200 if body["ok"] else 503
        if not self._is_staff(request):
            body = {k: ({"ok": v["ok"]} if isinstance(v, dict) else v) for k, v in body.items()}
        return Response(body, status=code)
