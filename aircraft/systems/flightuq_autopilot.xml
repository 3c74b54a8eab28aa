<?xml version="1.0"?>
<!--
  flightuq autopilot: heading (bank-to-turn), altitude hold and airspeed hold, run by JSBSim at FDM rate.

  Set from Python (flightuq/dynamics/jsbsim_fdm.py):
    flightuq/ap/engage               0 while trimming, 1 in flight (gates every channel below)
    flightuq/ap/heading-target-deg   true heading to turn to and hold
    flightuq/ap/bank-limit-rad       bank limit of the turn
    flightuq/ap/altitude-target-ft   altitude above sea level to hold
    flightuq/ap/airspeed-target-kt   true airspeed to hold
    flightuq/ap/throttle-trim        throttle found by the trim; the speed hold adds to it
    flightuq/guard/*                 failure thresholds
  Gains come from flightuq_gains_<aircraft>.xml, loaded before this file.

  The surface commands go to the stock FCS trim inputs (fcs/*-trim-cmd-norm), which every supported
  aircraft sums with the pilot command that JSBSim's trim sets, so the autopilot only adds a correction
  on top of the trimmed controls and engaging it causes no transient.

  Outputs:
    flightuq/guard/code       latched until Python clears it: 0 ok, 1 attitude, 2 altitude, 3 overload
    flightuq/monitor/peak-*   largest |altitude error| (ft), |airspeed error| (kt) and |bank| (deg) since
                              Python last cleared them: hold quality over a whole interval, not just its end
-->
<system name="flightuq autopilot">

  <property value="0">flightuq/ap/engage</property>
  <property value="0">flightuq/ap/heading-target-deg</property>
  <property value="0.5236">flightuq/ap/bank-limit-rad</property>
  <property value="5000">flightuq/ap/altitude-target-ft</property>
  <property value="100">flightuq/ap/airspeed-target-kt</property>
  <property value="0.7">flightuq/ap/throttle-trim</property>
  <property value="75">flightuq/guard/max-bank-deg</property>
  <property value="45">flightuq/guard/max-pitch-deg</property>
  <property value="0">flightuq/guard/min-altitude-ft</property>
  <property value="3.8">flightuq/guard/max-nz</property>
  <property value="-1.5">flightuq/guard/min-nz</property>
  <property value="0">flightuq/monitor/peak-altitude-error-ft</property>
  <property value="0">flightuq/monitor/peak-airspeed-error-kt</property>
  <property value="0">flightuq/monitor/peak-bank-deg</property>

  <channel name="flightuq heading" execute="flightuq/ap/engage">
    <!-- Heading error wrapped to (-pi, pi] so a turn always goes the short way round. -->
    <fcs_function name="flightuq/ap/heading-delta-rad">
      <function>
        <difference>
          <product>
            <property>flightuq/ap/heading-target-deg</property>
            <value>0.017453292519943295</value>
          </product>
          <property>attitude/psi-rad</property>
        </difference>
      </function>
    </fcs_function>
    <fcs_function name="flightuq/ap/heading-error-rad">
      <function>
        <atan2>
          <sin><property>flightuq/ap/heading-delta-rad</property></sin>
          <cos><property>flightuq/ap/heading-delta-rad</property></cos>
        </atan2>
      </function>
    </fcs_function>
    <!-- Bank command: proportional to the heading error, plus an integral that removes the small steady
         heading offset a straight-flight asymmetry (propeller torque, trim) leaves; without it the offset
         adds up decision after decision, since each command is relative to the current heading. The
         integral is reset (PID trigger < 0) while turning (|error| above a fraction of a degree): kept, the
         part wound up at the end of one turn would overshoot the end of the next one the same way. -->
    <fcs_function name="flightuq/ap/abs-heading-error-rad">
      <function><abs><property>flightuq/ap/heading-error-rad</property></abs></function>
    </fcs_function>
    <switch name="flightuq/ap/heading-integral-reset">
      <default value="0"/>
      <test value="-1">
        flightuq/ap/abs-heading-error-rad gt flightuq/gain/heading-integrate-within-rad
      </test>
    </switch>
    <pid name="flightuq/ap/bank-cmd-rad">
      <input>flightuq/ap/heading-error-rad</input>
      <kp>flightuq/gain/heading-to-bank</kp>
      <ki>flightuq/gain/heading-ki</ki>
      <kd>0</kd>
      <trigger>flightuq/ap/heading-integral-reset</trigger>
      <clipto>
        <min>-flightuq/ap/bank-limit-rad</min>
        <max>flightuq/ap/bank-limit-rad</max>
      </clipto>
    </pid>
    <summer name="flightuq/ap/bank-error-rad">
      <input>flightuq/ap/bank-cmd-rad</input>
      <input>-attitude/phi-rad</input>
    </summer>
    <pid name="flightuq/ap/roll-pi">
      <input>flightuq/ap/bank-error-rad</input>
      <kp>flightuq/gain/roll-kp</kp>
      <ki>flightuq/gain/roll-ki</ki>
      <kd>0</kd>
      <clipto><min>-1</min><max>1</max></clipto>
    </pid>
    <!-- Roll-rate damping from the measured rate (a PID derivative would kick when engaged). -->
    <fcs_function name="flightuq/ap/aileron-cmd">
      <function>
        <difference>
          <property>flightuq/ap/roll-pi</property>
          <product>
            <property>flightuq/gain/roll-kd</property>
            <property>velocities/p-aero-rad_sec</property>
          </product>
        </difference>
      </function>
      <clipto><min>-1</min><max>1</max></clipto>
      <output>fcs/roll-trim-cmd-norm</output>
    </fcs_function>
    <!-- Turn coordination: rudder against sideslip. -->
    <fcs_function name="flightuq/ap/rudder-cmd">
      <function>
        <product>
          <property>flightuq/gain/yaw-kbeta</property>
          <property>aero/beta-rad</property>
        </product>
      </function>
      <clipto><min>-1</min><max>1</max></clipto>
      <output>fcs/yaw-trim-cmd-norm</output>
    </fcs_function>
  </channel>

  <channel name="flightuq altitude" execute="flightuq/ap/engage">
    <!-- Altitude error -> climb-rate command (limited) -> PI on climb rate, plus pitch-rate damping. -->
    <summer name="flightuq/ap/altitude-error-ft">
      <input>flightuq/ap/altitude-target-ft</input>
      <input>-position/h-sl-ft</input>
    </summer>
    <pure_gain name="flightuq/ap/climb-cmd-fps">
      <input>flightuq/ap/altitude-error-ft</input>
      <gain>flightuq/gain/altitude-to-climb</gain>
      <clipto>
        <min>-flightuq/gain/climb-limit-fps</min>
        <max>flightuq/gain/climb-limit-fps</max>
      </clipto>
    </pure_gain>
    <summer name="flightuq/ap/climb-error-fps">
      <input>flightuq/ap/climb-cmd-fps</input>
      <input>-velocities/h-dot-fps</input>
    </summer>
    <pid name="flightuq/ap/climb-pi">
      <input>flightuq/ap/climb-error-fps</input>
      <kp>flightuq/gain/climb-kp</kp>
      <ki>flightuq/gain/climb-ki</ki>
      <kd>0</kd>
      <clipto><min>-1</min><max>1</max></clipto>
    </pid>
    <!-- Elevator is positive nose down: climb demand pulls (negative), pitch rate is damped, and the extra
         lift a banked turn needs (1/cos(phi) - 1) is fed forward. -->
    <fcs_function name="flightuq/ap/elevator-cmd">
      <function>
        <difference>
          <product>
            <property>flightuq/gain/pitch-kq</property>
            <property>velocities/q-aero-rad_sec</property>
          </product>
          <sum>
            <property>flightuq/ap/climb-pi</property>
            <product>
              <property>flightuq/gain/turn-feedforward</property>
              <difference>
                <quotient>
                  <value>1</value>
                  <cos><property>attitude/phi-rad</property></cos>
                </quotient>
                <value>1</value>
              </difference>
            </product>
          </sum>
        </difference>
      </function>
      <clipto><min>-1</min><max>1</max></clipto>
      <output>fcs/pitch-trim-cmd-norm</output>
    </fcs_function>
  </channel>

  <channel name="flightuq airspeed" execute="flightuq/ap/engage">
    <summer name="flightuq/ap/airspeed-error-kt">
      <input>flightuq/ap/airspeed-target-kt</input>
      <input>-velocities/vtrue-kts</input>
    </summer>
    <pid name="flightuq/ap/airspeed-pi">
      <input>flightuq/ap/airspeed-error-kt</input>
      <kp>flightuq/gain/airspeed-kp</kp>
      <ki>flightuq/gain/airspeed-ki</ki>
      <kd>0</kd>
      <clipto><min>-1</min><max>1</max></clipto>
    </pid>
    <summer name="flightuq/ap/throttle-cmd">
      <input>flightuq/ap/throttle-trim</input>
      <input>flightuq/ap/airspeed-pi</input>
      <clipto><min>0</min><max>1</max></clipto>
      <output>fcs/throttle-cmd-norm[0]</output>
      <output>fcs/throttle-cmd-norm[1]</output>
    </summer>
  </channel>

  <channel name="flightuq guards" execute="flightuq/ap/engage">
    <fcs_function name="flightuq/guard/abs-bank-deg">
      <function><abs><property>attitude/phi-deg</property></abs></function>
    </fcs_function>
    <fcs_function name="flightuq/guard/abs-pitch-deg">
      <function><abs><property>attitude/theta-deg</property></abs></function>
    </fcs_function>
    <!-- The first failure seen is kept (its own previous value is tested first) until Python clears it. -->
    <switch name="flightuq/guard/code">
      <default value="0"/>
      <test value="flightuq/guard/code">
        flightuq/guard/code ne 0
      </test>
      <test logic="OR" value="1">
        flightuq/guard/abs-bank-deg gt flightuq/guard/max-bank-deg
        flightuq/guard/abs-pitch-deg gt flightuq/guard/max-pitch-deg
      </test>
      <test value="2">
        position/h-sl-ft lt flightuq/guard/min-altitude-ft
      </test>
      <test logic="OR" value="3">
        accelerations/Nz gt flightuq/guard/max-nz
        accelerations/Nz lt flightuq/guard/min-nz
      </test>
    </switch>
  </channel>

  <channel name="flightuq monitor" execute="flightuq/ap/engage">
    <fcs_function name="flightuq/monitor/altitude-peak">
      <function>
        <max>
          <property>flightuq/monitor/peak-altitude-error-ft</property>
          <abs><property>flightuq/ap/altitude-error-ft</property></abs>
        </max>
      </function>
      <output>flightuq/monitor/peak-altitude-error-ft</output>
    </fcs_function>
    <fcs_function name="flightuq/monitor/airspeed-peak">
      <function>
        <max>
          <property>flightuq/monitor/peak-airspeed-error-kt</property>
          <abs><property>flightuq/ap/airspeed-error-kt</property></abs>
        </max>
      </function>
      <output>flightuq/monitor/peak-airspeed-error-kt</output>
    </fcs_function>
    <fcs_function name="flightuq/monitor/bank-peak">
      <function>
        <max>
          <property>flightuq/monitor/peak-bank-deg</property>
          <property>flightuq/guard/abs-bank-deg</property>
        </max>
      </function>
      <output>flightuq/monitor/peak-bank-deg</output>
    </fcs_function>
  </channel>

</system>
