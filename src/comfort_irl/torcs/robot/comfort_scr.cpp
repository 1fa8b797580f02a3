// comfort_scr: a TORCS 1.3.7 robot module that lets an SCR client drive its cars over UDP.
//
// Written for comfort-irl from the SCR protocol as comfort_irl.scr.codec implements it and from
// TORCS's robot interface (robot.h, car.h, track.h, raceman.h, robottools.h); it is not derived
// from the SCR championship's scr_server sources.
//
// Car i of this module (robot index i, 0..9) listens on 127.0.0.1:(BASE + i), BASE from the
// environment variable COMFORT_SCR_PORT (default 3001).  Per race:
//   rbNewRace  bind the port.
//   rbDrive    until identified: look for "SCR...(init a1 .. a19)" (1 s when the car is alone
//              in the race, 1 ms with other cars), hold the car, and
//              answer "***identified***" when one comes (an init without 19 numbers selects the
//              fallback angles -90, -80, ..., 90); after COMFORT_SCR_CONNECT_TIMEOUT_S (600 s)
//              without one, end the race.  So several cars of one race identify in any order.
//   then       (from the race start on; the 2 s pre-start is held silently; with a rolling
//              start, COMFORT_SCR_ROLLING_START_KMH > 0, the robot itself drives the car from
//              the grid on the axis up to that speed and hands it over at the start line,
//              distRaced >= 0, as the built-in env starts an episode) send the state
//              groups, wait COMFORT_SCR_TIMEOUT_MS (default 10 ms) for the controls; when
//              none come, the last controls are applied again.  "(meta 1)" answers "***restart***"
//              and ends the race for every car (vanilla TORCS has no in-race restart: the
//              launcher, comfort-irl torcs serve, starts the race again); a client may then
//              identify again.
//   rbShutdown (TORCS 1.3.7 calls it at the race end; it never calls rbEndRace) send
//              "***shutdown***" unless a restart was asked, print the car's counts, close.
// Sensors are in SCR's units and signs (see comfort_irl.sim.observation): angle = track axis
// - car heading, trackPos = toMiddle / (width/2), range finders at heading - a (positive angles
// look right), computed from TORCS's own track data (robottools' localisation), -1 when the car
// is off the road; rpm in 1/min.
// Every datagram the robot sends carries a trailing NUL (strlen + 1), as SCR servers do.

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <math.h>
#include <errno.h>
#include <unistd.h>
#include <sys/socket.h>
#include <sys/select.h>
#include <sys/time.h>
#include <netinet/in.h>
#include <arpa/inet.h>
#include <string>

#include <tgf.h>
#include <track.h>
#include <car.h>
#include <raceman.h>
#include <robottools.h>
#include <robot.h>

#define NBOTS 10
#define NTRACK 19
#define NOPP 36
#define NFOCUS 5
#define MSGLEN 1000
#define RANGE 200.0

static const char *MODNAME = "comfort_scr";

struct Bot {
    int sock;
    int port;
    bool identified;
    struct sockaddr_in client;
    double angles[NTRACK];  // range-finder angles [rad], + looks right
    // last controls (applied again when the client is late)
    float accel, brake, steer, clutch;
    int gear, focus;
    long steps, timeouts, dropped;
    double sensorS, waitS;  // time spent computing states and waiting for replies [s]
    double connectDeadline;  // when an unidentified car gives up and ends the race [s]
    bool restartAsked;
    bool handedOver;  // the client drives (after the rolling start, if any)
};

static Bot bots[NBOTS];
static tTrack *curTrack = NULL;

static double envNum(const char *name, double def) {
    const char *v = getenv(name);
    if (!v || !*v) return def;
    char *end;
    double d = strtod(v, &end);
    return (end == v) ? def : d;
}

static double nowS() {
    struct timeval tv;
    gettimeofday(&tv, NULL);
    return tv.tv_sec + 1e-6 * tv.tv_usec;
}

static void sendText(Bot &b, const std::string &text) {
    if (b.sock < 0 || !b.identified) return;
    sendto(b.sock, text.c_str(), text.size() + 1, 0, (struct sockaddr *)&b.client, sizeof(b.client));
}

// One datagram within timeout_s (< 0: wait forever); returns its length, -1 when none.
static int recvOne(Bot &b, char *buf, double timeout_s, struct sockaddr_in *from) {
    fd_set fds;
    FD_ZERO(&fds);
    FD_SET(b.sock, &fds);
    struct timeval tv, *tvp = NULL;
    if (timeout_s >= 0) {
        tv.tv_sec = (long)timeout_s;
        tv.tv_usec = (long)((timeout_s - tv.tv_sec) * 1e6);
        tvp = &tv;
    }
    int r = select(b.sock + 1, &fds, NULL, NULL, tvp);
    if (r <= 0) return -1;
    socklen_t len = sizeof(*from);
    int n = recvfrom(b.sock, buf, MSGLEN, 0, (struct sockaddr *)from, &len);
    if (n < 0) return -1;
    buf[n] = 0;
    return n;
}

// ----------------------------------------------------------------------------- parsing

// Find the first group "(tag v1 ...)" of text; fills vals (at most maxv) and returns the number
// of values read, -1 when the tag is absent, -2 when a value is not a number.
static int groupValues(const char *text, const char *tag, double *vals, int maxv) {
    size_t tl = strlen(tag);
    const char *p = text;
    while ((p = strchr(p, '(')) != NULL) {
        p++;
        while (*p == ' ' || *p == '\t') p++;
        if (strncmp(p, tag, tl) == 0 && (p[tl] == ' ' || p[tl] == '\t' || p[tl] == ')')) {
            const char *q = p + tl;
            int n = 0;
            for (;;) {
                while (*q == ' ' || *q == '\t') q++;
                if (*q == ')' || *q == 0) break;
                char *end;
                double d = strtod(q, &end);
                if (end == q || !isfinite(d)) return -2;
                if (*end != ' ' && *end != '\t' && *end != ')') return -2;
                if (n < maxv) vals[n] = d;
                n++;
                q = end;
            }
            if (*q != ')') return -2;
            return n;
        }
    }
    return -1;
}

static bool parseInit(Bot &b, const char *text) {
    if (strncmp(text, "SCR", 3) != 0) return false;
    double a[NTRACK];
    const char *g = strchr(text, '(');
    int n = g ? groupValues(g, "init", a, NTRACK) : -1;
    for (int i = 0; i < NTRACK; i++) {
        double deg = (n == NTRACK) ? a[i] : -90.0 + 10.0 * i;
        b.angles[i] = deg * M_PI / 180.0;
    }
    return true;
}

static float clip(double v, double lo, double hi) { return (float)(v < lo ? lo : v > hi ? hi : v); }

// Apply a control message as the codec reads it; false (controls unchanged) when malformed.
static bool parseControl(Bot &b, const char *text, int *meta) {
    static const char *tags[] = {"accel", "brake", "gear", "steer", "clutch", "focus", "meta"};
    double v[7][NFOCUS];
    int n[7];
    bool any = false;
    for (int t = 0; t < 7; t++) {
        n[t] = groupValues(text, tags[t], v[t], NFOCUS);
        if (n[t] == -2 || n[t] == 0) return false;
        if (n[t] > (t == 5 ? NFOCUS : 1)) return false;
        if (n[t] > 0) any = true;
    }
    if (!any) return false;
    b.accel = n[0] > 0 ? clip(v[0][0], 0, 1) : 0.0f;
    b.brake = n[1] > 0 ? clip(v[1][0], 0, 1) : 0.0f;
    int gear = n[2] > 0 ? (int)v[2][0] : 1;
    if (gear >= -1 && gear <= 6) b.gear = gear;  // the gearbox ignores other gears
    b.steer = n[3] > 0 ? clip(v[3][0], -1, 1) : 0.0f;
    b.clutch = n[4] > 0 ? clip(v[4][0], 0, 1) : 0.0f;
    int focus = n[5] > 0 ? (int)v[5][0] : 0;
    b.focus = (focus >= -90 && focus <= 90) ? focus : 360;
    *meta = n[6] > 0 ? (int)v[6][0] : 0;
    return true;
}

// ----------------------------------------------------------------------------- sensors

static bool onRoad(const tTrkLocPos &p) { return fabs(p.toMiddle) <= 0.5 * p.seg->width; }

// Distance from (x, y) along direction dir [rad] to the road's edge, at most RANGE.
static double rayLength(tTrackSeg *seg, double x, double y, double dir) {
    double c = cos(dir), s = sin(dir);
    tTrkLocPos p;
    double inside = 0.0, d;
    for (;;) {
        RtTrackGlobal2Local(seg, (tdble)(x + inside * c), (tdble)(y + inside * s), &p, TR_LPOS_MAIN);
        seg = p.seg;
        // the lateral distance to the nearer edge bounds the distance to the edge (straight and
        // circular edges of constant width); at least 1 m per step
        double margin = 0.5 * seg->width - fabs(p.toMiddle);
        d = inside + (margin > 1.0 ? margin : 1.0);
        if (d >= RANGE) {
            RtTrackGlobal2Local(seg, (tdble)(x + RANGE * c), (tdble)(y + RANGE * s), &p, TR_LPOS_MAIN);
            if (onRoad(p)) return RANGE;
            d = RANGE;
            break;
        }
        RtTrackGlobal2Local(seg, (tdble)(x + d * c), (tdble)(y + d * s), &p, TR_LPOS_MAIN);
        if (!onRoad(p)) break;
        inside = d;
        seg = p.seg;
    }
    double lo = inside, hi = d;  // on the road at lo, off at hi
    while (hi - lo > 1e-3) {
        double mid = 0.5 * (lo + hi);
        RtTrackGlobal2Local(seg, (tdble)(x + mid * c), (tdble)(y + mid * s), &p, TR_LPOS_MAIN);
        if (onRoad(p)) { lo = mid; seg = p.seg; } else hi = mid;
    }
    return 0.5 * (lo + hi);
}

static void fmtNum(std::string &out, double v) {
    char buf[32];
    snprintf(buf, sizeof(buf), " %g", (double)(float)v);
    out += buf;
}

static void group(std::string &out, const char *name, const double *v, int n) {
    out += "(";
    out += name;
    for (int i = 0; i < n; i++) fmtNum(out, v[i]);
    out += ")";
}

static void group1(std::string &out, const char *name, double v) { group(out, name, &v, 1); }

static void groupInt(std::string &out, const char *name, int v) {
    char buf[64];
    snprintf(buf, sizeof(buf), "(%s %d)", name, v);
    out += buf;
}

static std::string stateMessage(Bot &b, tCarElt *car, tSituation *s) {
    tTrackSeg *seg = car->_trkPos.seg;
    double x = car->_pos_X, y = car->_pos_Y, yaw = car->_yaw;
    double angle = RtTrackSideTgAngleL(&car->_trkPos) - yaw;
    NORM_PI_PI(angle);
    double trackPos = car->_trkPos.toMiddle / (0.5 * seg->width);
    bool off = fabs(trackPos) > 1.0;

    double track[NTRACK], focus[NFOCUS], opp[NOPP], wheels[4];
    for (int i = 0; i < NTRACK; i++) track[i] = off ? -1.0 : rayLength(seg, x, y, yaw - b.angles[i]);
    for (int i = 0; i < NFOCUS; i++) {
        focus[i] = (off || b.focus == 360) ? -1.0
                 : rayLength(seg, x, y, yaw - (b.focus + i - 2) * M_PI / 180.0);
    }
    for (int i = 0; i < NOPP; i++) opp[i] = RANGE;
    for (int k = 0; k < s->_ncars; k++) {
        tCarElt *o = s->cars[k];
        if (o == car) continue;
        double dx = o->_pos_X - x, dy = o->_pos_Y - y, dist = sqrt(dx * dx + dy * dy);
        if (dist >= RANGE) continue;
        double rel = yaw - atan2(dy, dx);  // + to the right, as the range finders
        NORM_PI_PI(rel);
        int sector = (int)floor((rel * 180.0 / M_PI + 180.0) / 10.0);
        if (sector < 0) sector = 0;
        if (sector >= NOPP) sector = NOPP - 1;
        if (dist < opp[sector]) opp[sector] = dist;
    }
    for (int i = 0; i < 4; i++) wheels[i] = car->_wheelSpinVel(i);

    std::string out;
    out.reserve(1200);
    group1(out, "angle", angle);
    group1(out, "curLapTime", car->_curLapTime);
    group1(out, "damage", car->_dammage);
    group1(out, "distFromStart", car->_distFromStartLine);
    group1(out, "distRaced", car->_distRaced);
    group1(out, "fuel", car->_fuel);
    groupInt(out, "gear", car->_gear);
    group1(out, "lastLapTime", car->_lastLapTime);
    group(out, "opponents", opp, NOPP);
    groupInt(out, "racePos", car->_pos);
    group1(out, "rpm", car->_enginerpm * 30.0 / M_PI);
    group1(out, "speedX", car->_speed_x * 3.6);
    group1(out, "speedY", car->_speed_y * 3.6);
    group1(out, "speedZ", car->_speed_z * 3.6);
    group(out, "track", track, NTRACK);
    group1(out, "trackPos", trackPos);
    group(out, "wheelSpinVel", wheels, 4);
    group1(out, "z", car->_pos_Z - RtTrackHeightL(&car->_trkPos));
    group(out, "focus", focus, NFOCUS);
    return out;
}

// ----------------------------------------------------------------------------- robot interface

// The rolling start: on the axis, aligned, up to `target` [m/s] by the start line.
static void rollingStart(tCarElt *car, double target) {
    double angle = RtTrackSideTgAngleL(&car->_trkPos) - car->_yaw;
    NORM_PI_PI(angle);
    double steer = (angle - 0.3 * car->_trkPos.toMiddle / (0.5 * car->_trkPos.seg->width)) / car->_steerLock;
    car->_steerCmd = clip(steer, -1, 1);
    double v = car->_speed_x;
    car->_accelCmd = clip(2.0 * (target - v), 0, 1);
    car->_brakeCmd = clip(0.5 * (v - target) - 0.5, 0, 1);
    // the lowest gear that keeps the engine at or below 7000 1/min at this speed, from the
    // car's ratios (wheel spin at the launch would fool an engine-speed rule): the gear
    // comfort_irl's env starts in (sim.physics.gear_for_speed), so the client takes over in it
    double r = car->_wheelRadius(REAR_LFT);
    int gear = 6;
    for (int g = 1; g <= 6; g++) {
        double rpm = v / r * car->_gearRatio[g + car->_gearOffset] * 30.0 / M_PI;
        if (rpm <= 7000.0) { gear = g; break; }
    }
    car->_gearCmd = gear;
}

static void endRaceForAll(tSituation *s) {
    for (int k = 0; k < s->_ncars; k++) s->cars[k]->_state |= RM_CAR_STATE_FINISH;
}

static void initTrack(int index, tTrack *track, void *carHandle, void **carParmHandle, tSituation *s) {
    curTrack = track;
    *carParmHandle = NULL;
}

static void newRace(int index, tCarElt *car, tSituation *s) {
    Bot &b = bots[index];
    memset(&b, 0, sizeof(b));
    b.sock = -1;
    b.gear = 0;
    b.port = (int)envNum("COMFORT_SCR_PORT", 3001) + index;
    for (int i = 0; i < NTRACK; i++) b.angles[i] = (-90.0 + 10.0 * i) * M_PI / 180.0;
    b.sock = socket(AF_INET, SOCK_DGRAM, 0);
    struct sockaddr_in addr;
    memset(&addr, 0, sizeof(addr));
    addr.sin_family = AF_INET;
    addr.sin_port = htons(b.port);
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    int one = 1;
    setsockopt(b.sock, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
    if (b.sock < 0 || bind(b.sock, (struct sockaddr *)&addr, sizeof(addr)) < 0) {
        fprintf(stderr, "%s %d: cannot bind 127.0.0.1:%d: %s\n", MODNAME, index, b.port, strerror(errno));
        fflush(stderr);
        exit(1);
    }
    b.connectDeadline = nowS() + envNum("COMFORT_SCR_CONNECT_TIMEOUT_S", 600.0);
    printf("%s %d: waiting for an SCR client on 127.0.0.1:%d\n", MODNAME, index, b.port);
    fflush(stdout);
}

// Not identified yet: look for an init (1 s alone in the race; 1 ms with other cars, so the
// race, which runs as fast as it can, waits for the clients without stopping the other cars);
// true once identified.
static bool tryIdentify(int index, Bot &b, tSituation *s) {
    char buf[MSGLEN + 1];
    struct sockaddr_in from;
    // alone in the race: wait here (up to 1 s per call) so that no race time passes before the
    // client is there (a car held for seconds on the grid drove its first lap differently)
    double wait = s->_ncars == 1 ? 1.0 : 0.001;
    if (recvOne(b, buf, wait, &from) >= 0 && parseInit(b, buf)) {
        b.client = from;
        b.identified = true;
        sendText(b, "***identified***");
        printf("%s %d: identified\n", MODNAME, index);
        fflush(stdout);
        return true;
    }
    if (nowS() > b.connectDeadline) {
        printf("%s %d: no client within COMFORT_SCR_CONNECT_TIMEOUT_S; ending the race\n", MODNAME, index);
        fflush(stdout);
        b.restartAsked = true;  // nobody to tell
        endRaceForAll(s);
    }
    return false;
}

static void drive(int index, tCarElt *car, tSituation *s) {
    Bot &b = bots[index];
    memset(&car->ctrl, 0, sizeof(tCarCtrl));
    if (b.sock < 0 || b.restartAsked || (!b.identified && !tryIdentify(index, b, s))) {
        car->_brakeCmd = 1.0f;  // held on the grid until its client is there
        return;
    }
    if (s->_raceState & RM_RACE_PRESTART) {  // hold the car until the start; the client waits
        car->_gearCmd = 0;
        return;
    }
    if (!b.handedOver) {
        double target = envNum("COMFORT_SCR_ROLLING_START_KMH", 0.0) / 3.6;
        if (target > 0.0 && car->_distRaced < 0.0) {
            rollingStart(car, target);
            return;
        }
        b.handedOver = true;
    }
    double t0 = nowS();
    sendText(b, stateMessage(b, car, s));
    b.steps++;
    double t1 = nowS();
    b.sensorS += t1 - t0;
    double timeout = envNum("COMFORT_SCR_TIMEOUT_MS", 10.0) * 1e-3;
    double deadline = nowS() + timeout;
    char buf[MSGLEN + 1];
    struct sockaddr_in from;
    bool got = false;
    for (;;) {
        double left = deadline - nowS();
        if (left < 0) left = 0;
        int n = recvOne(b, buf, left, &from);
        if (n < 0) break;
        if (strncmp(buf, "SCR", 3) == 0) {
            if (from.sin_addr.s_addr == b.client.sin_addr.s_addr && from.sin_port == b.client.sin_port) {
                continue;  // our client's identification retries, sent while the car rolled to the line
            }
            // another client identifying: it takes the car over from this state on
            parseInit(b, buf);
            b.client = from;
            sendText(b, "***identified***");
            sendText(b, stateMessage(b, car, s));
            continue;
        }
        int meta = 0;
        if (parseControl(b, buf, &meta)) {
            got = true;
            if (meta == 1) {
                sendText(b, "***restart***");
                b.restartAsked = true;
                endRaceForAll(s);
                car->_brakeCmd = 1.0f;
                return;
            }
            break;
        }
        b.dropped++;
    }
    if (!got) b.timeouts++;
    b.waitS += nowS() - t1;
    car->_accelCmd = b.accel;
    car->_brakeCmd = b.brake;
    car->_steerCmd = b.steer;
    car->_clutchCmd = b.clutch;
    car->_gearCmd = b.gear;
}

static void endRace(int index, tCarElt *car, tSituation *s) {}

static void shutdownBot(int index) {
    Bot &b = bots[index];
    if (b.sock >= 0) {
        if (!b.restartAsked) sendText(b, "***shutdown***");
        printf("%s %d: race over after %ld control steps, %ld without a reply in time, %ld datagrams dropped; "
               "%.1f us per state, %.1f us waiting per reply\n", MODNAME, index, b.steps, b.timeouts, b.dropped,
               b.steps ? 1e6 * b.sensorS / b.steps : 0.0, b.steps ? 1e6 * b.waitS / b.steps : 0.0);
        fflush(stdout);
        close(b.sock);
    }
    b.sock = -1;
    b.identified = false;
}

static int pitCmd(int index, tCarElt *car, tSituation *s) { return ROB_PIT_IM; }

static int initFuncPt(int index, void *pt) {
    tRobotItf *itf = (tRobotItf *)pt;
    itf->rbNewTrack = initTrack;
    itf->rbNewRace = newRace;
    itf->rbDrive = drive;
    itf->rbPitCmd = pitCmd;
    itf->rbEndRace = endRace;
    itf->rbShutdown = shutdownBot;
    itf->index = index;
    return 0;
}

extern "C" int comfort_scr(tModInfo *modInfo) {
    memset(modInfo, 0, NBOTS * sizeof(tModInfo));
    for (int i = 0; i < NBOTS; i++) {
        char name[32];
        snprintf(name, sizeof(name), "comfort_scr %d", i);
        modInfo[i].name = strdup(name);  // TORCS frees them when it unloads the module
        modInfo[i].desc = strdup(name);
        modInfo[i].fctInit = initFuncPt;
        modInfo[i].gfId = ROB_IDENT;
        modInfo[i].index = i;
    }
    return 0;
}
