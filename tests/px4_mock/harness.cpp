/* TEST FIXTURE: closed-loop-free scenario driver for the generated PX4 module, linked with
 * the module, the generated core and px4_mock_runtime.cpp (see tests/px4_mock/README.md).
 * Compile-time inputs: PX4_MOCK_MAIN (the module's <name>_main) and the px4::params names
 * PX4_MOCK_P_K1_R, PX4_MOCK_P_EN, PX4_MOCK_P_STALE, PX4_MOCK_P_DT_MIN, PX4_MOCK_P_DT_MAX.
 * Prints "KEY values..." lines that the test parses; "MARK name" lines split the log. */

#include <drivers/drv_hrt.h>
#include <px4_platform_common/module_params.h>
#include <px4_platform_common/px4_work_queue/ScheduledWorkItem.hpp>
#include <uORB/Publication.hpp>
#include <uORB/topics/parameter_update.h>
#include <uORB/topics/rate_ctrl_status.h>
#include <uORB/topics/vehicle_angular_velocity.h>
#include <uORB/topics/vehicle_attitude.h>
#include <uORB/topics/vehicle_attitude_setpoint.h>
#include <uORB/topics/vehicle_control_mode.h>
#include <uORB/topics/vehicle_land_detected.h>
#include <uORB/topics/vehicle_rates_setpoint.h>
#include <uORB/topics/control_allocator_status.h>
#include <uORB/topics/vehicle_thrust_setpoint.h>
#include <uORB/topics/vehicle_torque_setpoint.h>

#include <cmath>
#include <cstdio>
#include <cstring>

extern "C" int PX4_MOCK_MAIN(int argc, char *argv[]);
void px4_mock_set_time(hrt_abstime now);

static hrt_abstime g_t = 1000000;
static bool g_armed = true;

static int module(const char *command, const char *arg = nullptr)
{
	char name[] = "module";
	char cmd[32];
	char opt[32];
	std::snprintf(cmd, sizeof(cmd), "%s", command);
	std::snprintf(opt, sizeof(opt), "%s", arg ? arg : "");
	char *argv[] = {name, cmd, arg ? opt : nullptr, nullptr};
	std::fflush(stdout);
	const int rc = PX4_MOCK_MAIN(arg ? 3 : 2, argv);
	std::fflush(stdout);
	return rc;
}

static void mark(const char *name)
{
	std::printf("MARK %s\n", name);
	std::fflush(stdout);
}

/* PX4's stock controllers as far as the module can see them: their publications */
struct FakeRateControl {
	/* mc_rate_control advertises rate_ctrl_status in its constructor */
	FakeRateControl() { _status_pub.advertise(); }
	uORB::Publication<rate_ctrl_status_s> _status_pub{ORB_ID(rate_ctrl_status)};
};

struct FakeAttControl {
	/* mc_att_control publishes vehicle_rates_setpoint once attitude control is enabled */
	FakeAttControl()
	{
		vehicle_rates_setpoint_s sp{};
		_rates_pub.publish(sp);
	}
	uORB::Publication<vehicle_rates_setpoint_s> _rates_pub{ORB_ID(vehicle_rates_setpoint)};
};

/* control_allocator's CA_ROTOR* of a 4-rotor frame: px, py, km per rotor */
static void set_rotors(int count, const float geometry[4][3])
{
	px4_mock_param_set_named("CA_ROTOR_COUNT", static_cast<float>(count));

	for (int i = 0; i < 4; i++) {
		char name[24];
		std::snprintf(name, sizeof(name), "CA_ROTOR%d_PX", i);
		px4_mock_param_set_named(name, geometry[i][0]);
		std::snprintf(name, sizeof(name), "CA_ROTOR%d_PY", i);
		px4_mock_param_set_named(name, geometry[i][1]);
		std::snprintf(name, sizeof(name), "CA_ROTOR%d_KM", i);
		px4_mock_param_set_named(name, geometry[i][2]);
		std::snprintf(name, sizeof(name), "CA_ROTOR%d_CT", i);
		px4_mock_param_set_named(name, 6.5f);
	}
}

// ROMFS/px4fmu_common/init.d-posix/airframes: 10040_sihsim_quadx and 4001_gz_x500
static const float SIH_QUAD[4][3] {{1.f, 1.f, 0.05f}, {-1.f, -1.f, 0.05f}, {1.f, -1.f, -0.05f}, {-1.f, 1.f, -0.05f}};
static const float X500[4][3] {{0.13f, 0.22f, 0.05f}, {-0.13f, -0.20f, 0.05f}, {0.13f, -0.22f, -0.05f}, {-0.13f, 0.20f, -0.05f}};

static unsigned torque_pubs() { return px4_mock_orb_generation(ORB_ID(vehicle_torque_setpoint)); }

static void publish_mode(bool armed)
{
	vehicle_control_mode_s m{};
	m.timestamp = g_t;
	m.flag_armed = armed;
	m.flag_control_attitude_enabled = true;
	m.flag_control_rates_enabled = true;
	m.flag_control_altitude_enabled = true;
	px4_mock_orb_publish(ORB_ID(vehicle_control_mode), &m);
}

static void set_param(px4::params p, float value) { px4_mock_param_set(static_cast<int>(p), value); }

static void publish_param_update()
{
	parameter_update_s p{};
	p.timestamp = g_t;
	px4_mock_orb_publish(ORB_ID(parameter_update), &p);
}

/* one 400 Hz sample: optionally a fresh attitude (level) and a fresh setpoint (roll 0.2 rad,
 * thrust -0.6, or *setpoint when given), then the gyro sample that triggers the module */
static void step(bool fresh_setpoint = true, float gyro_x = 0.f, bool fresh_attitude = true,
		 const vehicle_attitude_setpoint_s *setpoint = nullptr)
{
	g_t += 2500;
	px4_mock_set_time(g_t);

	if (fresh_attitude) {
		vehicle_attitude_s att{};
		att.timestamp = g_t;
		att.timestamp_sample = g_t - 200;
		att.q[0] = 1.f;
		px4_mock_orb_publish(ORB_ID(vehicle_attitude), &att);
	}

	if (fresh_setpoint) {
		vehicle_attitude_setpoint_s sp{};

		if (setpoint != nullptr) {
			sp = *setpoint;

		} else {
			sp.q_d[0] = std::cos(0.1f);
			sp.q_d[1] = std::sin(0.1f);
			sp.thrust_body[2] = -0.6f;
		}

		sp.timestamp = g_t;
		px4_mock_orb_publish(ORB_ID(vehicle_attitude_setpoint), &sp);
	}

	vehicle_angular_velocity_s w{};
	w.timestamp = g_t;
	w.timestamp_sample = g_t - 100;
	w.xyz[0] = gyro_x;
	px4_mock_orb_publish(ORB_ID(vehicle_angular_velocity), &w);
	px4_mock_work_run(g_t);
}

/* step() with a level setpoint whose yaw moves at move_rate; returns the yaw torque */
static float step_yaw(float move_rate)
{
	vehicle_attitude_setpoint_s sp{};
	sp.q_d[0] = 1.f;
	sp.thrust_body[2] = -0.6f;
	sp.yaw_sp_move_rate = move_rate;
	step(true, 0.f, true, &sp);
	vehicle_torque_setpoint_s tq{};
	px4_mock_orb_copy(ORB_ID(vehicle_torque_setpoint), &tq);
	return tq.xyz[2];
}

static void print_outputs(const char *key, unsigned pubs_before)
{
	vehicle_torque_setpoint_s tq{};
	vehicle_thrust_setpoint_s th{};
	px4_mock_orb_copy(ORB_ID(vehicle_torque_setpoint), &tq);
	px4_mock_orb_copy(ORB_ID(vehicle_thrust_setpoint), &th);
	std::printf("%s pubs=%u torque=%.6f,%.6f,%.6f thrust=%.6f,%.6f,%.6f ts_sample=%llu now=%llu\n", key,
		    torque_pubs() - pubs_before, static_cast<double>(tq.xyz[0]), static_cast<double>(tq.xyz[1]),
		    static_cast<double>(tq.xyz[2]), static_cast<double>(th.xyz[0]), static_cast<double>(th.xyz[1]),
		    static_cast<double>(th.xyz[2]), static_cast<unsigned long long>(tq.timestamp_sample),
		    static_cast<unsigned long long>(g_t));
}

int main()
{
	for (unsigned i = 0; i < sizeof(px4_mock_param_defaults) / sizeof(px4_mock_param_defaults[0]); i++) {
		px4_mock_param_set(static_cast<int>(i), px4_mock_param_defaults[i]);
	}

	px4_mock_set_time(g_t);

	// PX4's controllers running: refused, naming them
	mark("refusals");
	FakeRateControl *rate_control = new FakeRateControl();
	std::printf("START_RATE_CONTROL rc=%d\n", module("start"));
	delete rate_control; // mc_rate_control stop

	{
		// some other torque publisher
		uORB::Publication<vehicle_torque_setpoint_s> other{ORB_ID(vehicle_torque_setpoint)};
		vehicle_torque_setpoint_s tq{};
		other.publish(tq);
		std::printf("START_TORQUE rc=%d\n", module("start"));
	}

	FakeAttControl *att_control = new FakeAttControl();
	std::printf("START_ATT_CONTROL rc=%d\n", module("start"));
	std::printf("START_BAD_FLAG rc=%d\n", module("start", "-x"));

	// -a: mc_att_control may keep running; CA_ROTOR* not set: geometry not checked
	mark("allow_att");
	std::printf("START_ALLOW_ATT rc=%d\n", module("start", "-a"));
	module("status");
	module("stop");
	step();
	delete att_control; // mc_att_control stop

	// a frame of another shape than the design's X quad, then another rotor count
	mark("x500");
	set_rotors(4, X500);
	std::printf("START_X500 rc=%d\n", module("start"));
	module("status");
	module("stop");
	step();
	mark("hex");
	set_rotors(6, SIH_QUAD);
	std::printf("START_HEX rc=%d\n", module("start"));
	module("stop");
	step();

	// the SIH quad: the design's shape
	mark("sih");
	set_rotors(4, SIH_QUAD);
	std::printf("START rc=%d\n", module("start"));
	// advertised at start, before any publish: a second generated module is refused
	std::printf("TORQUE_ADVERTISED_AT_START %d\n",
		    orb_exists(ORB_ID(vehicle_torque_setpoint), 0) == 0 ? 1 : 0);
	mark("scenario");

	vehicle_land_detected_s land{};
	land.timestamp = g_t;
	land.landed = false;
	px4_mock_orb_publish(ORB_ID(vehicle_land_detected), &land);

	// disarmed: nothing published
	publish_mode(false);
	unsigned before = torque_pubs();

	for (int i = 0; i < 10; i++) { step(); }

	print_outputs("DISARMED_START", before);

	// armed, attitude + rate control: one torque and thrust setpoint per gyro sample
	publish_mode(g_armed);
	before = torque_pubs();
	const unsigned thrust_before = px4_mock_orb_generation(ORB_ID(vehicle_thrust_setpoint));

	for (int i = 0; i < 400; i++) { step(); }

	std::printf("THRUST_PUBS %u\n", px4_mock_orb_generation(ORB_ID(vehicle_thrust_setpoint)) - thrust_before);
	print_outputs("ACTIVE", before);
	module("status");

	// setpoint stops: after the stale timeout the last one is held, control goes on
	before = torque_pubs();

	for (int i = 0; i < 80; i++) { step(false); }

	print_outputs("STALE", before);
	module("status");

	// setpoint back
	for (int i = 0; i < 20; i++) { step(); }

	// attitude estimate stops: zero torque after the stale timeout, the setpoint's thrust kept
	before = torque_pubs();

	for (int i = 0; i < 80; i++) { step(true, 0.f, false); }

	print_outputs("STALE_ATTITUDE", before);

	// attitude back: control resumes
	before = torque_pubs();

	for (int i = 0; i < 200; i++) { step(); }

	print_outputs("RESUMED", before);

	// non-finite gyro: zero torque, thrust passed through
	before = torque_pubs();
	step(true, NAN);
	print_outputs("NONFINITE", before);

	for (int i = 0; i < 200; i++) { step(); }

	print_outputs("AFTER_NONFINITE", before);

	// landed: zero torque (the core's rule); maybe_landed alone (early in a takeoff): control
	mark("landed");
	land.timestamp = g_t;
	land.landed = true;
	px4_mock_orb_publish(ORB_ID(vehicle_land_detected), &land);
	before = torque_pubs();

	for (int i = 0; i < 20; i++) { step(); }

	print_outputs("LANDED", before);
	land.landed = false;
	land.maybe_landed = true;
	px4_mock_orb_publish(ORB_ID(vehicle_land_detected), &land);
	before = torque_pubs();

	for (int i = 0; i < 20; i++) { step(); }

	print_outputs("MAYBE_LANDED", before);
	land.maybe_landed = false;
	px4_mock_orb_publish(ORB_ID(vehicle_land_detected), &land);

	// the allocator reports what it achieved: the observer is fed that
	mark("allocator");
	for (int i = 0; i < 20; i++) {
		step();
		control_allocator_status_s ca{};
		ca.timestamp = g_t;
		ca.unallocated_torque[0] = 0.01f;
		px4_mock_orb_publish(ORB_ID(control_allocator_status), &ca);
	}

	step();
	module("status");

	// a gap of 30 ms in the gyro samples (> DT_MAX): counted, control goes on
	mark("dt_gap");
	g_t += 30000;
	before = torque_pubs();
	step();
	print_outputs("DT_GAP", before);
	module("status");

	for (int i = 0; i < 200; i++) { step(); }

	// yaw feed-forward: a steady move rate, then a ramp of 2 rad/s^2 (the rate changing on every
	// sample), then a steady rate again
	mark("yaw_ff");

	for (int i = 0; i < 100; i++) { step_yaw(0.02f); }

	const float y0 = step_yaw(0.02f);
	const float y1 = step_yaw(0.02f);
	const float y2 = step_yaw(0.025f); // first change after a hold: no slope yet
	const float y3 = step_yaw(0.03f);  // slope 2 rad/s^2 fed forward
	const float y4 = step_yaw(0.03f);  // held while the rate stays
	float prev = y4;
	float drop = 0.f; // the largest fall of one sample: the feed-forward ending
	int drop_at = -1;

	for (int i = 0; i < 60; i++) {
		const float y = step_yaw(0.03f); // 0 once the rate has not changed for the stale timeout

		if (y - prev < drop) {
			drop = y - prev;
			drop_at = i;
		}

		prev = y;
	}

	std::printf("YAW_FF y0=%.9f y1=%.9f y2=%.9f y3=%.9f y4=%.9f drop=%.9f drop_at=%d\n",
		    static_cast<double>(y0), static_cast<double>(y1), static_cast<double>(y2),
		    static_cast<double>(y3), static_cast<double>(y4), static_cast<double>(drop), drop_at);

	for (int i = 0; i < 200; i++) { step(); }

	// gyro stops: the watchdog publishes one zero setpoint after the stale timeout
	before = torque_pubs();
	g_t += 50000;
	px4_mock_set_time(g_t);
	std::printf("WATCHDOG_EARLY ran=%d\n", px4_mock_work_run(g_t));
	print_outputs("GYRO_WAIT", before);
	g_t += 70000;
	px4_mock_set_time(g_t);
	std::printf("WATCHDOG_LATE ran=%d\n", px4_mock_work_run(g_t));
	print_outputs("GYRO_TIMEOUT", before);

	for (int i = 0; i < 200; i++) { step(); }

	// mc_rate_control started while the module runs: reported once
	mark("rate_control_started");
	rate_control = new FakeRateControl();

	for (int i = 0; i < 500; i++) { step(); }

	module("status");
	delete rate_control;

	for (int i = 0; i < 500; i++) { step(); }

	mark("parameters");

	// values outside the module.yaml range: the set is rejected, the controller keeps running
	const float stale = px4_mock_param_value(static_cast<int>(px4::params::PX4_MOCK_P_STALE));
	const float k1_r = px4_mock_param_value(static_cast<int>(px4::params::PX4_MOCK_P_K1_R));
	set_param(px4::params::PX4_MOCK_P_K1_R, -1.f);
	set_param(px4::params::PX4_MOCK_P_STALE, 20.f);
	publish_param_update();
	before = torque_pubs();

	for (int i = 0; i < 10; i++) { step(); }

	print_outputs("REJECTED", before);

	// the stale timeout of 20 s was refused with the set: the previous one still applies
	before = torque_pubs();

	for (int i = 0; i < 80; i++) { step(true, 0.f, false); }

	print_outputs("STALE_AFTER_REJECT", before);

	for (int i = 0; i < 200; i++) { step(); }

	set_param(px4::params::PX4_MOCK_P_K1_R, k1_r);
	set_param(px4::params::PX4_MOCK_P_STALE, stale);
	publish_param_update();
	step();

	// in range, but rejected by the core (dt_max < dt_min): named by its status code
	const float dt_min = px4_mock_param_value(static_cast<int>(px4::params::PX4_MOCK_P_DT_MIN));
	const float dt_max = px4_mock_param_value(static_cast<int>(px4::params::PX4_MOCK_P_DT_MAX));
	set_param(px4::params::PX4_MOCK_P_DT_MIN, 0.01f);
	set_param(px4::params::PX4_MOCK_P_DT_MAX, 0.005f);
	publish_param_update();
	before = torque_pubs();

	for (int i = 0; i < 10; i++) { step(); }

	print_outputs("CORE_REJECTED", before);
	set_param(px4::params::PX4_MOCK_P_DT_MIN, dt_min);
	set_param(px4::params::PX4_MOCK_P_DT_MAX, dt_max);
	publish_param_update();
	step();
	module("status");

	for (int i = 0; i < 200; i++) { step(); }

	mark("end_parameters");

	// disabled: one zero setpoint, then nothing
	set_param(px4::params::PX4_MOCK_P_EN, 0.f);
	publish_param_update();
	before = torque_pubs();

	for (int i = 0; i < 10; i++) { step(); }

	print_outputs("DISABLED", before);
	set_param(px4::params::PX4_MOCK_P_EN, 1.f);
	publish_param_update();

	for (int i = 0; i < 100; i++) { step(); }

	// disarm: one zero setpoint, then nothing
	publish_mode(false);
	before = torque_pubs();

	for (int i = 0; i < 10; i++) { step(); }

	print_outputs("DISARMED", before);
	mark("disarmed_status");
	module("status");
	mark("end_disarmed_status");

	// stop: the work item exits on its next cycle
	module("stop");
	step();
	std::printf("STOPPED rc=%d\n", module("status"));
	std::printf("TORQUE_ADVERTISED_AFTER_STOP %d\n",
		    orb_exists(ORB_ID(vehicle_torque_setpoint), 0) == 0 ? 1 : 0);
	return 0;
}
