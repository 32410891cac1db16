MODULE BothrowThrow
  !***********************************************************************************
  ! bothrow throw server for ABB IRC5 controllers (RobotWare 6, option 616-1 PC Interface
  ! / Socket Messaging), protocol versions 1 and 2. See docs/real-cell/protocol.md and rapid.md.
  !
  ! One client at a time, one throw at a time:
  !   HELLO <version>            -> HELLO <version> <name>   | ERR unsupported-version
  !   PING <token>               -> PONG <token>
  !   THROW <seq> <s> <t> <y> <z> -> ACK <seq> | NAK <seq> <reason>,
  !                                 then DONE <seq> <cycle_s> | FAIL <seq> <reason>
  !   BYE                        -> connection closed
  ! Version 2 (the client's HELLO says which) reports in DONE the throw's cycle time, from
  ! the trigger to the robot back above the pick pose, ready for the next pick, measured with
  ! a clock; version 1 sends DONE <seq> alone.
  ! A THROW before HELLO is answered ERR no-hello, a line over MAX_LINE characters
  ! ERR line-too-long (its rest is discarded up to the next newline), anything else
  ! ERR bad-request. Units on the wire are SI (m, s); RAPID positions are mm.
  !
  ! Every value is checked here against this module's own bounds, whatever the client
  ! checked. A link error or IDLE_TIMEOUT s of silence ends the session (the robot goes to
  ! pSafe) and the server accepts the next client; a throw that fails or takes longer than
  ! THROW_TIMEOUT s is answered FAIL, with the robot at pSafe and the gripper open.
  !
  ! This module has not run on a real IRC5 or in RobotStudio: see docs/real-cell/rapid.md.
  !***********************************************************************************

  CONST num PROTOCOL_VERSION := 2;
  CONST num MIN_PROTOCOL_VERSION := 1;
  CONST string ROBOT_NAME := "bothrow-rapid-IRB340";
  ! The controller's address on the cell network and the throw server's port.
  CONST string SERVER_IP := "192.168.125.1";
  CONST num SERVER_PORT := 5500;
  ! Seconds of client silence before it is dropped (an idle client pings every few seconds).
  CONST num IDLE_TIMEOUT := 30;
  ! Seconds a whole throw (pick, throw, return) may take before it is aborted with FAIL.
  CONST num THROW_TIMEOUT := 5;
  ! Longest line, characters before its newline (a CR counts): a RAPID string holds 80.
  CONST num MAX_LINE := 80;
  ! Longest number field: sign, digits and a point, no exponent.
  CONST num MAX_NUMBER := 12;
  ! Seconds the gripper needs to close on the object.
  CONST num GRIP_TIME := 0.08;
  ! Seconds from the throw trigger to the TCP leaving the pick pose (the simulators'
  ! sims.motion.ThrowMove.latency): t counts from the trigger.
  CONST num MOVE_LATENCY := 0.075;

  ! Bounds, SI units. Keep them equal to (or narrower than) the client's paper preset.
  CONST num S_MIN := -0.2;
  CONST num S_MAX := 0.2;
  CONST num T_MIN := 0.060;
  CONST num T_MAX := 0.110;
  CONST num Y_MIN := 0.04;
  CONST num Y_MAX := 0.10;
  CONST num Z_MIN := 0.04;
  CONST num Z_MAX := 0.09;
  CONST num MAX_SEQ := 8388607;

  ! Throwing move limits: 4 m/s TCP speed, 40 m/s^2 path acceleration (sims.motion.ThrowMove).
  CONST speeddata vThrow := [4000, 500, 5000, 1000];
  CONST speeddata vTravel := [2000, 500, 5000, 1000];
  CONST num ACC_MAX := 40;

  ! Tool, belt work object (x along the belt, y across it towards the bucket, z up) and
  ! poses: set these on the cell during commissioning, and the reference copies below to
  ! the same values. The bounds hold in the belt frame only while the PERS data keep their
  ! commissioned values, so CellDataOk compares them at start and before every throw.
  PERS tooldata tGripper := [TRUE, [[0, 0, 120], [1, 0, 0, 0]], [0.8, [0, 0, 40], [1, 0, 0, 0], 0, 0, 0]];
  PERS wobjdata wobjBelt := [FALSE, TRUE, "", [[0, 0, -900], [1, 0, 0, 0]], [[0, 0, 0], [1, 0, 0, 0]]];
  CONST tooldata tGripperRef := [TRUE, [[0, 0, 120], [1, 0, 0, 0]], [0.8, [0, 0, 40], [1, 0, 0, 0], 0, 0, 0]];
  CONST wobjdata wobjBeltRef := [FALSE, TRUE, "", [[0, 0, -900], [1, 0, 0, 0]], [[0, 0, 0], [1, 0, 0, 0]]];
  ! The pick pose on the belt centre line at the pick height (s = 0); s shifts it along y.
  CONST robtarget pPickBase := [[0, 0, 50], [0, 1, 0, 0], [0, 0, 0, 0], [9E9, 9E9, 9E9, 9E9, 9E9, 9E9]];
  ! The safe pose: above the belt, clear of the bucket and of people at the guard.
  CONST robtarget pSafe := [[0, 0, 250], [0, 1, 0, 0], [0, 0, 0, 0], [9E9, 9E9, 9E9, 9E9, 9E9, 9E9]];

  ! Digital output driving the gripper's 5/2 solenoid valve: 1 closes, 0 opens (spring
  ! return: a lost signal opens the gripper, never throws by surprise while moving).
  ! Declared in the I/O configuration as doGripper.

  VAR socketdev server;
  VAR socketdev client;
  VAR bool listening := FALSE;
  VAR bool accepted := FALSE;
  VAR bool greeted := FALSE;
  ! The version the client greeted with.
  VAR num version := 1;
  ! Times a throw from the start of its move to the robot ready for the next pick.
  VAR clock clkCycle;
  ! Received text not yet split into lines, the start of a line whose newline has not come,
  ! and whether the rest of an over-long line is being discarded.
  VAR string pending := "";
  VAR string partial := "";
  VAR bool discarding := FALSE;
  VAR string line := "";
  VAR bool lineTooLong := FALSE;
  VAR errnum ERR_THROW_TIMEOUT := -1;
  VAR intnum intThrowTimeout;
  VAR bool timedOut := FALSE;

  PROC main()
    BookErrNo ERR_THROW_TIMEOUT;
    SetDO doGripper, 0;
    IF NOT CellDataOk() THEN
      ErrWrite "bothrow", "tGripper or wobjBelt differ from tGripperRef / wobjBeltRef";
      EXIT;
    ENDIF
    SafePose;
    WHILE TRUE DO
      IF NOT listening THEN
        Listen;
      ENDIF
      ServeClient;
    ENDWHILE
  ERROR
    ! An error no routine below recovers from: leave the cell safe and stop.
    ErrWrite "bothrow", "server stopped, ERRNO " + NumToStr(ERRNO, 0);
    SetDO doGripper, 0;
    SocketClose client;
    SocketClose server;
    SafePose;
    RAISE;
  ENDPROC

  PROC Listen()
    SocketClose server;
    SocketCreate server;
    SocketBind server, SERVER_IP, SERVER_PORT;
    SocketListen server;
    listening := TRUE;
  ENDPROC

  ! Accept one client and serve it until BYE. A link error or silence ends the session, never
  ! the program: the handler returns to main, whose loop accepts the next client.
  PROC ServeClient()
    accepted := FALSE;
    SocketAccept server, client \Time:=WAIT_MAX;
    accepted := TRUE;
    greeted := FALSE;
    pending := "";
    partial := "";
    discarding := FALSE;
    Serve;
    SocketClose client;
    SafePose;
  ERROR
    IF ERRNO = ERR_SOCK_CLOSED OR ERRNO = ERR_SOCK_TIMEOUT THEN
      SocketClose client;
      IF NOT accepted THEN
        ! The listening socket failed, not a client: main makes a new one.
        ErrWrite \W, "bothrow", "listening socket failed, ERRNO " + NumToStr(ERRNO, 0);
        listening := FALSE;
        WaitTime 1;
      ENDIF
      SafePose;
      RETURN;
    ENDIF
    RAISE;
  ENDPROC

  ! Serve one client until it says BYE; link errors go to ServeClient's handler.
  PROC Serve()
    VAR string kind;
    VAR num n;
    VAR num seq;
    VAR num vals{4};
    VAR string reason;
    VAR num cycle;
    WHILE TRUE DO
      ReadLine;
      kind := Field(line, 1);
      n := FieldCount(line);
      IF lineTooLong THEN
        Send "ERR line-too-long";
      ELSEIF kind = "BYE" AND n = 1 THEN
        RETURN;
      ELSEIF kind = "PING" AND n = 2 THEN
        IF IntField(line, 2, 0, seq) THEN
          Send "PONG " + NumToStr(seq, 0);
        ELSE
          Send "ERR bad-request";
        ENDIF
      ELSEIF kind = "HELLO" AND n = 2 THEN
        IF IntField(line, 2, 0, seq) AND seq >= MIN_PROTOCOL_VERSION AND seq <= PROTOCOL_VERSION THEN
          greeted := TRUE;
          version := seq;
          Send "HELLO " + NumToStr(version, 0) + " " + ROBOT_NAME;
        ELSE
          Send "ERR unsupported-version";
          RETURN;
        ENDIF
      ELSEIF kind = "THROW" AND NOT greeted THEN
        Send "ERR no-hello";
      ELSEIF kind = "THROW" AND n = 6 AND IntField(line, 2, 1, seq) THEN
        reason := CheckThrow(line, vals);
        IF reason = "" AND NOT CellDataOk() reason := "cell-data";
        IF reason <> "" THEN
          Send "NAK " + NumToStr(seq, 0) + " " + reason;
        ELSE
          Send "ACK " + NumToStr(seq, 0);
          DoThrow vals{1}, vals{2}, vals{3}, vals{4}, reason, cycle;
          IF reason = "" AND version >= 2 THEN
            Send "DONE " + NumToStr(seq, 0) + " " + NumToStr(cycle, 6);
          ELSEIF reason = "" THEN
            Send "DONE " + NumToStr(seq, 0);
          ELSE
            Send "FAIL " + NumToStr(seq, 0) + " " + reason;
          ENDIF
        ENDIF
      ELSE
        Send "ERR bad-request";
      ENDIF
    ENDWHILE
  ENDPROC

  ! Parse the four values of a THROW line into vals and check each against the bounds;
  ! returns "" when all are valid, else the NAK reason.
  FUNC string CheckThrow(string ln, INOUT num vals{*})
    VAR string names{4} := ["s", "t", "y", "z"];
    VAR num lo{4} := [S_MIN, T_MIN, Y_MIN, Z_MIN];
    VAR num hi{4} := [S_MAX, T_MAX, Y_MAX, Z_MAX];
    VAR string f;
    FOR i FROM 1 TO 4 DO
      f := Field(ln, i + 2);
      IF NOT IsDecimal(f) RETURN "bad-number " + names{i};
      IF NOT StrToVal(f, vals{i}) RETURN "bad-number " + names{i};
      ! Written as "inside", not "not outside": a NaN fails every comparison.
      IF NOT (vals{i} >= lo{i} AND vals{i} <= hi{i}) RETURN "bounds " + names{i};
    ENDFOR
    RETURN "";
  ENDFUNC

  ! Whether f is a plain decimal (optional sign, digits, at most one point, no exponent) of at
  ! most MAX_NUMBER characters, so StrToVal can give neither an infinity nor a NaN.
  FUNC bool IsDecimal(string f)
    VAR num i := 1;
    VAR num digits := 0;
    VAR num points := 0;
    VAR string c;
    IF StrLen(f) = 0 OR StrLen(f) > MAX_NUMBER RETURN FALSE;
    WHILE i <= StrLen(f) DO
      c := StrPart(f, i, 1);
      IF StrMemb(c, 1, STR_DIGIT) THEN
        digits := digits + 1;
      ELSEIF c = "." THEN
        points := points + 1;
      ELSEIF i > 1 OR (c <> "-" AND c <> "+") THEN
        RETURN FALSE;
      ENDIF
      i := i + 1;
    ENDWHILE
    RETURN digits > 0 AND points <= 1;
  ENDFUNC

  ! Whether the tool and work object still hold their commissioned values (another task or
  ! the FlexPendant can change PERS data; the bounds mean nothing in a moved frame).
  FUNC bool CellDataOk()
    VAR bool ok;
    ok := SamePose(tGripper.tframe, tGripperRef.tframe);
    ok := ok AND SamePose(wobjBelt.uframe, wobjBeltRef.uframe);
    ok := ok AND SamePose(wobjBelt.oframe, wobjBeltRef.oframe);
    ok := ok AND tGripper.robhold = tGripperRef.robhold;
    ok := ok AND wobjBelt.robhold = wobjBeltRef.robhold;
    ok := ok AND wobjBelt.ufprog = wobjBeltRef.ufprog;
    ok := ok AND wobjBelt.ufmec = wobjBeltRef.ufmec;
    ok := ok AND Abs(tGripper.tload.mass - tGripperRef.tload.mass) < 0.01;
    RETURN ok;
  ENDFUNC

  ! Whether two frames agree within 0.1 mm and 1E-4 in each quaternion component.
  FUNC bool SamePose(pose a, pose b)
    VAR bool ok;
    ok := Distance(a.trans, b.trans) < 0.1;
    ok := ok AND Abs(a.rot.q1 - b.rot.q1) < 1E-4 AND Abs(a.rot.q2 - b.rot.q2) < 1E-4;
    ok := ok AND Abs(a.rot.q3 - b.rot.q3) < 1E-4 AND Abs(a.rot.q4 - b.rot.q4) < 1E-4;
    RETURN ok;
  ENDFUNC

  ! Pick the object at lateral position s (m) and throw it by (y, z) m along the
  ! acceleration-limited move, the gripper's open command t s after the trigger; back above
  ! the pick pose, ready for the next pick. result is "" when the throw is done, else the
  ! FAIL reason (timeout, safe-pose); cycle is the seconds from the trigger to the robot
  ! back above the pick pose: the clock runs from the start of the throwing move, which the
  ! trigger precedes by MOVE_LATENCY.
  PROC DoThrow(num s, num t, num y, num z, INOUT string result, INOUT num cycle)
    VAR robtarget pPick;
    VAR robtarget pEnd;
    VAR triggdata trigOpen;
    result := "";
    cycle := 0;
    timedOut := FALSE;
    CONNECT intThrowTimeout WITH TrapThrowTimeout;
    ITimer \Single, THROW_TIMEOUT, intThrowTimeout;
    pPick := Offs(pPickBase, 0, 1000 * s, 0);
    pEnd := Offs(pPick, 0, 1000 * y, 1000 * z);
    SetDO doGripper, 0;
    MoveJ Offs(pPick, 0, 0, 60), vTravel, z10, tGripper \WObj:=wobjBelt;
    MoveL pPick, vTravel, fine, tGripper \WObj:=wobjBelt;
    SetDO doGripper, 1;
    WaitTime GRIP_TIME;
    IF timedOut RAISE ERR_THROW_TIMEOUT;
    ! The open command is tied to the motion, not to the program pointer: MOVE_LATENCY - t s
    ! before the TCP leaves pPick (after it, when negative), so the trigger is MOVE_LATENCY s
    ! before the move starts.
    TriggEquip trigOpen, 0 \Start, MOVE_LATENCY - t \DOp:=doGripper, 0;
    PathAccLim TRUE \AccMax:=ACC_MAX, TRUE \DecelMax:=ACC_MAX;
    ClkReset clkCycle;
    ClkStart clkCycle;
    TriggL pEnd, vThrow, trigOpen, fine, tGripper \WObj:=wobjBelt;
    SetDO doGripper, 0;
    ! Back along the same path under the same limits, to above the pick pose.
    MoveL pPick, vThrow, z10, tGripper \WObj:=wobjBelt;
    PathAccLim FALSE, FALSE;
    MoveL Offs(pPick, 0, 0, 60), vTravel, fine, tGripper \WObj:=wobjBelt;
    ClkStop clkCycle;
    cycle := MOVE_LATENCY + ClkRead(clkCycle);
    IDelete intThrowTimeout;
    IF timedOut RAISE ERR_THROW_TIMEOUT;
  ERROR
    IDelete intThrowTimeout;
    IF ERRNO = ERR_PATH_STOP OR ERRNO = ERR_THROW_TIMEOUT THEN
      result := "timeout";
    ELSE
      result := "safe-pose";
    ENDIF
    ErrWrite \W, "bothrow", "throw aborted (" + result + "), ERRNO " + NumToStr(ERRNO, 0);
    StopMove;
    ClearPath;
    StartMove;
    PathAccLim FALSE, FALSE;
    SetDO doGripper, 0;
    SafePose;
    RETURN;
  ENDPROC

  ! The throw's time-out. A RAISE in a trap routine goes to the system error handler, which
  ! stops the program; ProcerrRecovery instead raises ERR_PATH_STOP in the routine running
  ! the move (DoThrow), whose handler answers FAIL and goes to pSafe. The flag covers the
  ! steps between moves.
  TRAP TrapThrowTimeout
    timedOut := TRUE;
    ProcerrRecovery \SyncLastMoveInst;
  ENDTRAP

  PROC SafePose()
    PathAccLim FALSE, FALSE;
    MoveJ pSafe, vTravel, fine, tGripper \WObj:=wobjBelt;
  ENDPROC

  ! Set line to the next line without its newline (and a CR before it), or lineTooLong to
  ! TRUE for a line over MAX_LINE characters, whose rest is discarded up to its newline.
  ! SocketReceive without \ReadNoOfBytes returns what has arrived (up to 80 characters).
  PROC ReadLine()
    VAR num nl;
    lineTooLong := FALSE;
    line := "";
    WHILE TRUE DO
      IF StrLen(pending) = 0 THEN
        SocketReceive client \Str:=pending \Time:=IDLE_TIMEOUT;
      ENDIF
      nl := FindChar(pending, 1, "\0A");
      IF nl <= StrLen(pending) THEN
        IF discarding OR StrLen(partial) + nl - 1 > MAX_LINE THEN
          lineTooLong := TRUE;
        ELSE
          line := partial + Head(pending, nl - 1);
        ENDIF
        partial := "";
        discarding := FALSE;
        pending := Tail(pending, nl + 1);
        IF StrLen(line) > 0 THEN
          IF StrPart(line, StrLen(line), 1) = "\0D" line := Head(line, StrLen(line) - 1);
        ENDIF
        RETURN;
      ENDIF
      IF discarding OR StrLen(partial) + StrLen(pending) > MAX_LINE THEN
        discarding := TRUE;
        partial := "";
      ELSE
        partial := partial + pending;
      ENDIF
      pending := "";
    ENDWHILE
  ENDPROC

  PROC Send(string text)
    SocketSend client \Str:=text + "\0A";
  ENDPROC

  ! StrFind that accepts any start: StrLen(s) + 1 (not found) when from is past the end,
  ! where StrFind itself would fail (an empty string has no position 1).
  FUNC num FindChar(string s, num from, string set)
    IF from > StrLen(s) RETURN StrLen(s) + 1;
    RETURN StrFind(s, from, set);
  ENDFUNC

  ! The first n characters of s ("" for n <= 0).
  FUNC string Head(string s, num n)
    IF n <= 0 RETURN "";
    RETURN StrPart(s, 1, n);
  ENDFUNC

  ! s from position from to its end ("" past the end).
  FUNC string Tail(string s, num from)
    IF from > StrLen(s) RETURN "";
    RETURN StrPart(s, from, StrLen(s) - from + 1);
  ENDFUNC

  ! Number of space-separated fields in ln (single spaces; an empty field makes it invalid).
  ! WHILE loops throughout: a FOR whose end is below its start counts down in RAPID.
  FUNC num FieldCount(string ln)
    VAR num n := 1;
    VAR num i := 1;
    IF StrLen(ln) = 0 RETURN 0;
    WHILE i <= StrLen(ln) DO
      IF StrPart(ln, i, 1) = " " n := n + 1;
      i := i + 1;
    ENDWHILE
    RETURN n;
  ENDFUNC

  ! Field k (1-based) of ln, "" when absent or empty.
  FUNC string Field(string ln, num k)
    VAR num first := 1;
    VAR num sep;
    VAR num i := 2;
    WHILE i <= k DO
      first := FindChar(ln, first, " ") + 1;
      i := i + 1;
    ENDWHILE
    IF first > StrLen(ln) RETURN "";
    sep := FindChar(ln, first, " ");
    RETURN Head(Tail(ln, first), sep - first);
  ENDFUNC

  ! Field k as an integer in [lo, MAX_SEQ]: one to seven digits only. Each test is its own
  ! IF: RAPID evaluates every operand of OR, and StrFind fails on an empty string.
  FUNC bool IntField(string ln, num k, num lo, INOUT num value)
    VAR string f;
    f := Field(ln, k);
    IF StrLen(f) = 0 OR StrLen(f) > 7 RETURN FALSE;
    IF StrFind(f, 1, STR_DIGIT \NotInSet) <= StrLen(f) RETURN FALSE;
    IF NOT StrToVal(f, value) RETURN FALSE;
    RETURN value >= lo AND value <= MAX_SEQ;
  ENDFUNC
ENDMODULE
